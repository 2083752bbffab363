"""The training room's ``leaderid`` commands, one module per job; app/cli.py declares the tree."""
