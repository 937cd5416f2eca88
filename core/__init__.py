"""metrostand: a plugin-based metrology test-stand framework."""

__version__ = "0.1.0"
