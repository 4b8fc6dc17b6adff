"""Hovercraft controllers: nominal model, conventional NMPC ("DMPC") and an offline loop."""

from controllers.hovercraft.model import load_params, nominal_rhs
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings
from controllers.integrators import rk4_step

__all__ = ["HovercraftNMPC", "NmpcSettings", "load_params", "nominal_rhs", "rk4_step"]
