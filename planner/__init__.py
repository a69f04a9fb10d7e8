"""The numerical core of the roadheader planner: numpy, casadi and shapely in, dataclasses out.

Four roles, one subpackage each, over a shared model:

- ``planner.model``: what a request is made of (vehicle, roadway, limits, requirements), what a
  plan is, the error hierarchy, and the shared units and angle conventions;
- ``planner.planning``: the correction plan itself: the swept-area geometry, the CasADi NLP,
  the candidate search with verification and diagnosis, exact-area refinement, baselines;
- ``planner.estimation``: the SVD-based unscented Kalman filter, its process and measurement
  model, and the measurement gates;
- ``planner.control``: the sliding-mode tracking law and the online tracker (gate, filter,
  replan, command, hold);
- ``planner.sim``: the simulated machine, closed-loop runs and scenarios, gain tuning.

Dependencies point one way: ``sim -> control -> (estimation, planning) -> model``. Nothing here
imports FastAPI, pydantic or httpx, or does I/O (tests/test_architecture.py).
"""
