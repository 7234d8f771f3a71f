"""Which key a distributed run signs with: secure by default.

- The scenario names ``[security] key_file``: that key signs the bus states and every
  MAVLink link (companion and ground station), as the scenario's author set it up; a
  ground station then needs the key too. It wins over ``--insecure``.
- No key named: the launcher writes a fresh random key, ``RUN_KEY`` (0600) in the run
  folder, and signs the bus states with it. The MAVLink links stay unsigned: they are
  loopback UDP on this machine, where a process could reach the unsigned ground-station
  port anyway, and a key made for one run is one no ground station holds (MAVSDK cannot
  sign at all); so QGroundControl and MAVSDK on the GCS port work unchanged.
- ``--bus-key FILE`` (formation-swarm run): that key signs the bus states, the links
  unsigned as for a run's own key. A swarm spread over hosts needs it (or the
  scenario's key): each host's own fresh key would refuse the others' states.
- ``--insecure``: no key; every companion warns that its bus is unsigned.

Lockstep runs have no network: their "bus" is a function call inside one process that
nothing else can reach, so no key is made and nothing is signed there.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from messages import run_folder
from messages.signing import read_key_file, write_new_key_file

RUN_KEY = run_folder.RUN_KEY     # the run folder's own key, made when the scenario names none


@dataclass(frozen=True)
class RunKeys:
    bus_key: bytes | None       # signs and checks the bus states (None: unsigned bus)
    key_file: Path | None       # where it is, for the children's command lines
    links_signed: bool          # the MAVLink links too (the scenario's own key only)
    origin: str                 # "scenario", "run", "given" or "insecure", for what we tell people

    def describe(self) -> str:
        if self.origin == "scenario":
            return f"bus states and MAVLink links signed with the scenario's key {self.key_file}"
        if self.origin == "run":
            return (f"bus states signed with a fresh key for this run, {self.key_file} "
                    "(MAVLink links unsigned: ground stations need no key)")
        if self.origin == "given":
            return f"bus states signed with the key {self.key_file} (MAVLink links unsigned)"
        return ("UNSIGNED (--insecure): any process that reaches the bus can steer "
                "the aircraft with a forged state")


def run_keys(scenario_key_file: Path | None, scenario_key_where: str, out_dir: Path,
             insecure: bool, bus_key_file: Path | None = None) -> RunKeys:
    """Decide, and make the run's key if it is the run's to make."""
    if scenario_key_file is not None:
        return RunKeys(read_key_file(scenario_key_file, scenario_key_where), scenario_key_file,
                       True, "scenario")
    if bus_key_file is not None:
        return RunKeys(read_key_file(bus_key_file, "--bus-key"), Path(bus_key_file), False,
                       "given")
    if insecure:
        return RunKeys(None, None, False, "insecure")
    path = Path(out_dir) / RUN_KEY
    return RunKeys(write_new_key_file(path, f"run folder {out_dir}"), path, False, "run")
