"""Room: report (ROS-free), what a recorded or simulated day comes to.

- :mod:`.html`: ``lbl report BAG --out DIR`` writes one self-contained HTML page of the day.
- :mod:`.field_day`: the figures of a simulated field day from its bag, the one-screen summary.
"""
