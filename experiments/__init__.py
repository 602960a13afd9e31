"""Shipped experiment definitions (TOML), installed as package data ``zoomvs.experiments``."""
