"""Test kit for code that talks MAVLink to the formation SITL or to a companion.

Shipped with the package so that people testing their own MAVLink code can use it from
their own test suites: ``fake_autopilot`` is a scripted autopilot on a loopback UDP
socket (no physics) for driving a companion without the 6-DOF SITL.
"""
