"""The names of the files a run writes into its run folder, in one place.

The launcher, the SITL, the lockstep runner and the report all write into one folder
and read each other's files back, so the names are a contract like the bus keys: every
writer takes its name from here, and ``FILES`` lists them all (docs/cli.md's "What a
run folder holds" is checked against it by tests/test_docs_match_code.py). A name with
``{sysid}`` is one file per vehicle; the figures' names are ``FIGURES``.
"""
from __future__ import annotations

SCENARIO_COPY = "scenario.toml"         # the scenario as flown (the report reads it back)
TLOG = "vehicle_{sysid}.tlog"           # each vehicle's MAVLink telemetry
METRICS = "metrics.json"                # errors, criteria, verdict (swarm.report.run_report)
FIELD = "field.json"                    # field conditions' seed and classes (sitl.field)
FAULTS = "faults.json"                  # what the faults did (swarm.scenario.faults)
RADIO = "radio.json"                    # the radio and what it cost (companion.radio)
GROUND_STATION = "ground_station.json"  # the launcher as a ground station (a mission)
SITL_PACING = "sitl_pacing.json"        # the SITL's deadline misses and lag
COMPANION_LOG = "companion_{sysid}.log"  # distributed: each companion's output
SITL_LOG = "sitl.log"                   # distributed: the SITL's output
RUN_KEY = "swarm.key"                   # distributed: the run's own bus key (swarm.run.security)
MCAP = "run.mcap"                       # report --mcap: the run for Foxglove
OVERRIDES = "overrides.json"            # run --set/--seed/--scatter-m (swarm.scenario.overrides)
SORTIE = "sortie.json"                  # ground starts: takeoffs, guidance, landings (lockstep)

FILES = (SCENARIO_COPY, TLOG, METRICS, FIELD, FAULTS, RADIO, GROUND_STATION, SITL_PACING,
         COMPANION_LOG, SITL_LOG, RUN_KEY, MCAP, OVERRIDES, SORTIE)
# A run's figures (swarm.report.plots draws them, swarm.report.figures says where).
FIGURES = ("fig3_trajectories_3d.png", "fig4_distance.png", "fig5_diff_speed.png",
           "fig6_azimuth.png", "fig7_elevation.png", "top_view.png", "min_separation.png",
           "slot_error.png", "shape_over_time.png")


def tlog_name(sysid: int) -> str:
    return TLOG.format(sysid=sysid)


def companion_log_name(sysid: int) -> str:
    return COMPANION_LOG.format(sysid=sysid)
