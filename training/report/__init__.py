"""``leaderid report``: the paper's comparison as markdown with PNG figures and tables, the
hiding–task frontier, and the README blocks generated from the bundled metrics."""
