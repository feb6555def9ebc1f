"""System identification of soft actuators (SPEC §9.3): ARX, ARMAX, OE and
Box–Jenkins models by ``sippy-unipi``, validation, residual analysis and
continuous-time conversion."""
