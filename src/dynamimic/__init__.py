"""dynamimic: human motion capture -> dynamically consistent humanoid robot motion.

Pipeline (data flows one way): mocap -> retarget -> control (inverse dynamics) -> analysis.
"""

__version__ = "0.1.0"
