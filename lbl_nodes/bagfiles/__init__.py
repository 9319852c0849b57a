"""Bag tools without ROS: read, smooth, merge, recover and check rosbag2 MCAP recordings.

They use rosbags and mcap only (no rclpy, no DDS), so they run on any laptop with the
project installed. Modules: :mod:`.typestore` (Jazzy types + lbl_msgs), :mod:`.scan` (the
project's MCAP reader: every record and CRC verified), :mod:`.read` (bags, and several bags of
one day, as the day), :mod:`.configs` (the day's configurations on ``/lbl/config``),
:mod:`.write` (bags with every CRC), :mod:`.smooth` (``lbl smooth``), :mod:`.merge`
(``lbl merge``), :mod:`.recover` (``lbl bag recover|check``) and :mod:`.simulated` (a bag of
a simulated day).
"""

from __future__ import annotations

from lbl_estimator.errors import LblError

__all__ = ["BagError"]


class BagError(LblError):
    """A bag cannot be used: the message names the path and what is wrong with it."""
