"""Wire models of the v1 contract: every request and answer of the service, as pydantic models.

JSON, SI units, the unit in every numeric field's name, angles in degrees, the mine frame of
docs/model.md. Field names are fixed by the contract (docs/api.md); fields may be added. Every
request model is strict (no string-to-number coercion), rejects unknown fields, and rejects NaN
and infinities, so bad input fails here with the offending field's path, before it is sent.

Modules: ``base`` (number types, the strict base model, poses), ``roadway`` (the straight form or
a centre line with bends; the answer's corridor), ``keep_out`` (keep-out zones), ``plans``
(plans), ``comparisons`` (plan comparisons), ``tracker`` (the tracker's parameters and one step's
outputs, shared by sessions and simulations), ``sessions`` (tracking sessions), ``simulations``
(closed-loop runs), ``problems`` (problem details, health), ``units`` (headings and bearings).
Import the models from this package. They need pydantic alone: the service's conversions to the
planner's types are ``api.schemas``'.
"""

from __future__ import annotations

from roadheader_client.models.base import (
    INTEGRAL,
    Angle,
    Coord,
    Length,
    PlannerName,
    PointModel,
    PointOut,
    PoseModel,
    PoseOut,
    SlipRatio,
    WheelSpeedsOut,
    Wire,
    degrees_at_most,
)
from roadheader_client.models.comparisons import (
    MAX_VARIANTS,
    CompareOut,
    CompareRequestModel,
    CompareRowOut,
    VariantModel,
)
from roadheader_client.models.keep_out import (
    KeepOutModel,
    PolygonModel,
)
from roadheader_client.models.plans import (
    CandidateOut,
    GeometryOut,
    LimitsModel,
    MetricsOut,
    PlanOut,
    PlanRequestModel,
    RequirementsModel,
    SlipModel,
    SolverOut,
    StepOut,
    VehicleModel,
)
from roadheader_client.models.problems import (
    FieldErrorOut,
    LivezOut,
    PoolOut,
    ProblemOut,
    ReadyzOut,
    RelaxationOut,
)
from roadheader_client.models.roadway import (
    ELEMENT_KINDS,
    ArcElementModel,
    CentreLineModel,
    ChainageTickOut,
    CorridorOut,
    LineElementModel,
    LineStringOut,
    RoadwayModel,
)
from roadheader_client.models.sessions import (
    RFC3339,
    MeasurementModel,
    MeasurementOut,
    MeasurementRecordOut,
    RelocaliseModel,
    SessionCreatedOut,
    SessionCreateModel,
    SessionOut,
    SessionStatus,
    Timestamp,
)
from roadheader_client.models.simulations import (
    MAX_SIMULATION_STEPS,
    NoiseModelIn,
    SimulationMetricsOut,
    SimulationOut,
    SimulationRequestModel,
    SimulationStepOut,
    StartOffsetModel,
)
from roadheader_client.models.tracker import (
    CommandOut,
    ControllerModel,
    EstimateOut,
    FaultOut,
    FilterModel,
    Gain,
    GateModel,
    MeasurementCheckOut,
    PoseErrorOut,
    Ratio,
    ReplanModel,
    Sigma,
    StepPolicyModel,
    TrackerStatus,
)

__all__ = [
    "ELEMENT_KINDS",
    "INTEGRAL",
    "MAX_SIMULATION_STEPS",
    "MAX_VARIANTS",
    "RFC3339",
    "Angle",
    "ArcElementModel",
    "CandidateOut",
    "CentreLineModel",
    "ChainageTickOut",
    "CommandOut",
    "CompareOut",
    "CompareRequestModel",
    "CompareRowOut",
    "ControllerModel",
    "Coord",
    "CorridorOut",
    "EstimateOut",
    "FaultOut",
    "FieldErrorOut",
    "FilterModel",
    "Gain",
    "GateModel",
    "GeometryOut",
    "KeepOutModel",
    "Length",
    "LimitsModel",
    "LineElementModel",
    "LineStringOut",
    "LivezOut",
    "MeasurementCheckOut",
    "MeasurementModel",
    "MeasurementOut",
    "MeasurementRecordOut",
    "MetricsOut",
    "NoiseModelIn",
    "PlanOut",
    "PlanRequestModel",
    "PlannerName",
    "PointModel",
    "PointOut",
    "PolygonModel",
    "PoolOut",
    "PoseErrorOut",
    "PoseModel",
    "PoseOut",
    "ProblemOut",
    "Ratio",
    "ReadyzOut",
    "RelaxationOut",
    "RelocaliseModel",
    "ReplanModel",
    "RequirementsModel",
    "RoadwayModel",
    "SessionCreateModel",
    "SessionCreatedOut",
    "SessionOut",
    "SessionStatus",
    "Sigma",
    "SimulationMetricsOut",
    "SimulationOut",
    "SimulationRequestModel",
    "SimulationStepOut",
    "SlipModel",
    "SlipRatio",
    "SolverOut",
    "StartOffsetModel",
    "StepOut",
    "StepPolicyModel",
    "Timestamp",
    "TrackerStatus",
    "VariantModel",
    "VehicleModel",
    "WheelSpeedsOut",
    "Wire",
    "degrees_at_most",
]
