"""Robot + eye-in-hand camera descriptions (TOML), installed as package data ``zoomvs.robots``.

One file per robot; see :mod:`zoomvs.robot` for the format.
"""
