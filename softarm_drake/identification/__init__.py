"""System identification of soft actuators (``docs/identification.md``): ARX, ARMAX, OE and
Box–Jenkins models by ``sippy-unipi``, validation, residual analysis and
continuous-time conversion."""
