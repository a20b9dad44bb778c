"""The registry of the diagnosis's candidate effects: the base classes and helpers
(:mod:`.effect_base`) and the built-in effects, which register themselves on import
(:mod:`.effects_loads`: loads, instruments, timing; :mod:`.effects_body`: the body model and the
keypoints). ``make_effects(names)`` builds them by name; user effects register with
``register_effect``."""
from __future__ import annotations

from .effect_base import (REGISTRY, Effect, NotApplicable, Param, body_inertia, make_effects,  # noqa: F401
                          register_effect, root_regressor_map, urdf_inertials)
from .effects_body import (ArmMotionEffect, ArmPostureEffect, ArmSwingEffect, BodyMassEffect,
                           KeypointOffsetEffect, SegmentInertiaEffect)
from .effects_loads import (AirDragEffect, FilterMismatchEffect, GravityTiltEffect,
                            InnerSkiShareEffect, LiftEffect, PlateGainEffect, PlateOffsetEffect,
                            SnowFrictionEffect, TimeOffsetEffect)

__all__ = ["Effect", "Param", "NotApplicable", "REGISTRY", "register_effect", "make_effects",
           "AirDragEffect", "FilterMismatchEffect", "GravityTiltEffect", "InnerSkiShareEffect",
           "LiftEffect", "PlateGainEffect", "PlateOffsetEffect", "SnowFrictionEffect",
           "TimeOffsetEffect", "ArmMotionEffect", "ArmPostureEffect", "ArmSwingEffect", "KeypointOffsetEffect", "SegmentInertiaEffect",
           "BodyMassEffect",
           "root_regressor_map", "body_inertia", "urdf_inertials"]
