"""Offline tools on top of the gateway's step: replay, evaluation, calibration, plots, demo."""
