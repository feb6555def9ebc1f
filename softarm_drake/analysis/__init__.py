"""Analysis of linear models: stability, margins, frequency responses."""
