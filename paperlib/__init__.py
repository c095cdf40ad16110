"""paperlib: a reproduction of Asadi, Cater, Misra & Littman (2018), multi-step models for model-based RL."""

__version__ = "0.1.0"
