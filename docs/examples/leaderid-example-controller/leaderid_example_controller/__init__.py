"""An example team for leaderid (see team.py)."""

from leaderid_example_controller.team import HuddleTeam

__all__ = ["HuddleTeam"]
