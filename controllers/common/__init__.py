"""What the vehicles' controllers share: RK4 discretisation, solver-setting checks, reference
trajectories and the telemetry status codes."""
