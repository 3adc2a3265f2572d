"""vsqp-link: ANDI, INDI and LL-INDI on a simulated Variable Skew Quad Plane, and a
MAVLink HIL bridge that records everything to MCAP."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("vsqp-link")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
