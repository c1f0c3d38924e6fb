"""The ``dhcvt`` command line: a thin shell over ``acquisition``, ``ident`` and ``hysteresis``."""

__version__ = "0.1.0"
