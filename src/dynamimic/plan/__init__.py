"""The look-ahead (beyond the paper): a whole-body trajectory optimisation over the clip's contacts.

contacts.py makes the contact plan (footsteps and timing the robot can take), targets.py the reference
at the knots, ocp.py a knot's Crocoddyl action model, solve.py the receding windows and the Plan,
check.py the answer checked with Pinocchio.
"""

from .check import PlanError
from .ocp import Margins, Weights
from .solve import TRACKED, Plan, plan_motion

__all__ = ["Margins", "Plan", "PlanError", "TRACKED", "Weights", "plan_motion"]
