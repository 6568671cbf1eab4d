"""Shipped parameter files (YAML): vehicle, controller, plant, profiles and scenarios.

Installed as the package ``octo_params`` so that the files travel with a wheel;
``autopilot.config`` finds them through :func:`importlib.resources.files`.
"""
