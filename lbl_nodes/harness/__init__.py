"""Room: harness, the simulation orchestration (the only place that knows the step protocol).

:mod:`.protocol` (phases, requests, acks, the participant), :mod:`.ports` (the byte barrier on
the simulated serial lines), :mod:`.master` (the step master ``lbl-sim-clock`` and the stepping
core).
"""
