"""Controllers, training stages and evaluations of leaderid (imports ``sim``, never ``app``)."""
