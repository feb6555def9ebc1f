"""Fitting the arm model to a real arm (``docs/model_fit.md``): the
excitation experiment, the open-loop simulation of its commands and the
parameter fit."""
