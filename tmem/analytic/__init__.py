"""Closed forms and exact statics the simulator is verified against (``tmem verify``, tests)."""
