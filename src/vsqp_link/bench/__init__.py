"""The speed and memory figures ``vsqp-link bench`` prints: the loopback loop
(:mod:`vsqp_link.bench.loop`), the MAVLink HIL path (:mod:`vsqp_link.bench.hil`) and
the live view's cost (:mod:`vsqp_link.bench.live`). Tests never assert wall-clock
times; these modules measure them, each against a baseline of the same run."""

from vsqp_link.bench.loop import run_all

__all__ = ["run_all"]
