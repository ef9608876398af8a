"""climbgen: GPI wheel-position controllers, derived, quantized and generated as C99."""

__version__ = "0.1.0"
