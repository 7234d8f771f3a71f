"""Test kit for code that talks MAVLink to the formation SITL or to a companion.

Shipped with the package so that people testing their own MAVLink code can use it from
their own test suites:

- ``plugin``: the pytest plugin (loaded by the ``pytest11`` entry point) with the
  fixtures ``formation_sitl``, ``formation_zenoh`` and ``formation_run``;
- ``sitl_process.Sitl``, ``bus.Bus``, ``runs.run_scenario``: what those fixtures use, for
  use without pytest;
- ``waits.wait_for``, ``waits.wait_message``: waiting with a deadline;
- ``fake_autopilot``: a scripted autopilot on a loopback UDP socket (no physics) for
  driving a companion without the 6-DOF SITL.
"""
from formation_testing.waits import wait_for, wait_message

__all__ = ["wait_for", "wait_message"]
