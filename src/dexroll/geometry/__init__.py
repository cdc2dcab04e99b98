"""Parametric surfaces, Montana's forms, atlases and support maps (``docs/architecture.md``)."""

from dexroll.geometry.body import BODY_TYPES, ConvexBody, icosphere, register_body
from dexroll.geometry.forms import MontanaForms, gauss_frame, montana_forms
from dexroll.geometry.implicit import ImplicitConvexBody, RadialChart
from dexroll.geometry.models import body_from_args, body_from_dict, load_model, save_model
from dexroll.geometry.plane import Plane, lower_finger, upper_finger
from dexroll.geometry.quadrics import Ellipsoid, LinearDirectionChart, Sphere
from dexroll.geometry.superquadric import Superquadric
from dexroll.geometry.surface import Chart, ParametricSurface
from dexroll.geometry.torus import Torus, TorusChart

__all__ = [
    "BODY_TYPES", "Chart", "ConvexBody", "Ellipsoid", "ImplicitConvexBody", "LinearDirectionChart",
    "MontanaForms", "ParametricSurface", "Plane", "RadialChart", "Sphere", "Superquadric", "Torus",
    "TorusChart", "body_from_args", "body_from_dict", "gauss_frame", "icosphere", "load_model",
    "lower_finger", "montana_forms", "register_body", "save_model", "upper_finger",
]
