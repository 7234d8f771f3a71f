"""swarm: one command flies a whole scenario (formation-swarm).

It is the one package that imports both sides: the SITL (plant, inner loop, MAVLink
vehicle) and the companion (outer loop), in lockstep in one process or as real
processes on UDP and Zenoh; and it turns what a run logged into the paper's figures
and metrics.
"""
