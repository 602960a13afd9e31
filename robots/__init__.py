"""Robot and eye-in-hand camera descriptions (TOML), installed as package data ``zoomvs.robots``.

The free-flying camera of the paper's simulations needs none; the Pinocchio arm plants (Panda, UR5)
add their descriptions here.
"""
