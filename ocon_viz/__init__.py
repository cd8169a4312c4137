"""Designs you can look at and simulate: the linkage's scene, an interactive HTML viewer (plotly), GIF/PNG
renders (matplotlib) and a MuJoCo export of the closed loop. Reads design files (``ocon_env.design_file``).

plotly (extra ``viz``) and mujoco (extra ``sim``) are imported where they are used; every entry point
says how to install the one it needs.
"""
