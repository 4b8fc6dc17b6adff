"""Tilt-rotor tricopter: position NMPC and the NMHE that learns mass and wind forces
(paper 001, Mehndiratta and Kayacan), as a MAVLink process on PX4's offboard attitude
interface."""
