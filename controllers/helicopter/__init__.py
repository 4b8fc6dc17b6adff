"""Helicopter controllers of issue 13 (paper 002): the explicit NMPC of Liu, Chen and Andrews
(2012) by its Taylor-expansion closed form, with integral action or the disturbance observer."""
