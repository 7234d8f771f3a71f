"""swarm: one command flies a whole scenario (formation-swarm).

It is the one package that imports both sides: the SITL (plant, inner loop, MAVLink
vehicle) and the companion (outer loop), in lockstep in one process or as real
processes on UDP and Zenoh; and it turns what a run logged into the paper's figures
and metrics.

By concern, in groups lowest first, each importing only earlier groups
(tests/test_swarm_layers.py): the fork server every part starts its helpers from
(``children``, ``warm_children``); ``scenario`` (what a run flies) and ``kernels`` (the
lockstep's compiled paths); ``run`` (the runners) and ``report`` (what a run leaves);
``watch`` (the live view); ``campaign`` (many runs); ``commands`` and ``cli`` (the command
line).
"""
