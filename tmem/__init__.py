"""tmem: moving-element ensemble simulator of train-track dynamics over hanging sleepers."""

__version__ = "0.1.0"
