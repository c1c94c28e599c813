"""The two velocity command types a base or nav2 may speak, by the parameter value naming them.

nav2 on Jazzy publishes ``TwistStamped`` where ``enable_stamped_cmd_vel`` is true and ``Twist``
otherwise; the governor and the simulated robot take either, named the same way.
"""

from __future__ import annotations

from geometry_msgs.msg import Twist, TwistStamped

CMD_VEL_TYPES: dict[str, type] = {"twist": Twist, "twist_stamped": TwistStamped}
