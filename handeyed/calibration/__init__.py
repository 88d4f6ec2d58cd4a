"""Calibration: sessions of prompted captures, the fitter, the fit report, calibration mode.

It builds on :mod:`handeyed.profile` (what a fit produces) and :mod:`handeyed.vision` (what a
capture measures); nothing on the hot path imports it.
"""
