"""The version of the cvip-sim distribution (recorded in every dataset it writes)."""

__version__ = "0.1.0"
