"""Planning the correction: the plan with the least exact derived area within every limit.

``geometry`` (the swept region and its exact areas, shapely), ``nlp`` (the CasADi NLP on a
smooth surrogate of that area, its variables, parameters and constraint rows named by its
layout), ``candidates`` (a request in the NLP frame, each solve verified and scored exactly),
``search`` (which candidates to solve and which plan wins; warm starts; keep-out zones added
when needed), ``zones`` (keep-out zones as the NLP sees them), ``diagnosis`` (what an
infeasible request needs) with ``step_search`` (its step-count search), ``refine``
(improvement on the exact area itself), ``assemble`` (a plan from controls) and ``baselines``
(the arc heuristic and pure pursuit, also the NLP's initial guess).
"""

from planner.planning.candidates import violations
from planner.planning.geometry import area_metrics, score, swept_region
from planner.planning.search import PlannerOptions, WarmStart, plan, warm_up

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
