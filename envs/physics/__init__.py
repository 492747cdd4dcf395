"""Physics backends: point-mass double integrators and N MuJoCo quadrotors in one compiled model, with the
disturbances that act on their bodies (wind, vehicle randomisation). Imports only ``herdsim.controllers``."""
