"""Planning the correction: the plan with the least exact derived area within every limit.

``geometry`` (the swept region and its exact areas, shapely), ``nlp`` (the CasADi NLP on a
smooth surrogate of that area), ``search`` (the candidate solves, verification, exact scoring and
the choice; warm starts), ``step_search`` and the diagnosis of infeasible requests, ``refine``
(improvement on the exact area itself), ``assemble`` (a plan from controls) and ``baselines``
(the arc heuristic and pure pursuit, also the NLP's initial guess).
"""

from planner.planning.geometry import area_metrics, score, swept_region
from planner.planning.search import PlannerOptions, WarmStart, plan, violations, warm_up

__all__ = [
    "PlannerOptions",
    "WarmStart",
    "area_metrics",
    "plan",
    "score",
    "swept_region",
    "violations",
    "warm_up",
]
