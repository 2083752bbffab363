"""The documentation's reference pages, generated from the code: ``leaderid docs reference``.

Each page is rendered from the object that also does the work -- the argparse tree of
``app/cli.py``, the pydantic models of a study file and of the settings, the export's column lists,
the participant API's OpenAPI schema and ``sim``'s docstrings -- so a page cannot say what the code
does not do. ``--check`` compares the committed pages with a fresh rendering (the tests and CI run it).
"""
