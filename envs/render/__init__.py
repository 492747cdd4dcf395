"""Offscreen rendering (headless GL backend selection, a swarm renderer over ``mujoco.Renderer``) and video
files. Imports only ``herdsim.controllers``."""
