"""The benchmark's definitions, independent of any backend: scenarios and layouts, tasks (timelines, rewards,
terminations), the swarm metrics, and the robustness configuration. Imports only ``herdsim.controllers``."""
