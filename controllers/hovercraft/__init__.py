"""Hovercraft controllers: nominal model, conventional NMPC ("DMPC") and an offline loop."""

from controllers.common.integrators import rk4_step
from controllers.hovercraft.model import load_params, nominal_rhs
from controllers.hovercraft.nmpc import HovercraftNMPC, NmpcSettings

__all__ = ["HovercraftNMPC", "NmpcSettings", "load_params", "nominal_rhs", "rk4_step"]
