"""Field robot of paper 004: NMPC steering the yaw rate along a path, with the NMHE that
learns the speed and the traction parameters alpha and kappa, over MAVLink (HIL_GPS)."""
