"""The render service: episodes become frames, videos and figures; stimulus sets for a human
study are built here (imports ``sim`` and ``training``, never ``app``)."""
