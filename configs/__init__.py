"""The bundled configs: airframe, autopilot, scenarios, Zenoh examples.

This folder is installed as the package ``formation_configs`` (pyproject.toml maps it),
so that a wheel carries it and ``importlib.resources`` finds it wherever the package is
installed; ``messages.distribution`` is how the code reads it. Nothing to import here.
"""
