"""One vehicle started on the ground (as ``formation-sitl --sysid 1 --on-ground``) and
the native MAVSDK connected to its companion link, for the MAVSDK tests that fly from
the ground. Import after ``pytest.importorskip("mavsdk")``."""
from __future__ import annotations

from sitl_support import Client, ThreadedVehicles
from test_sitl_ground import _ground_spec
from test_sitl_mavsdk import _free_udp_port, _until

GEAR_SINK_LIMIT_MPS = 7 * 0.3048          # 14 CFR 23.473's 7 ft/s (docs/sitl.md, Landing)


class Run:
    """One vehicle on the ground and MAVSDK connected to its companion link."""

    def __init__(self, firmware: str, speedup: float, params: dict | None = None):
        from mavsdk import ComponentType, Configuration, Mavsdk
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.telemetry import Telemetry
        port = _free_udp_port()
        self.gcs = Client()
        spec = _ground_spec(1, port, self.gcs.port, firmware)
        spec.vehicles[0].params = dict(params or {})
        self.vehicle = ThreadedVehicles(spec, speedup=speedup)
        self.sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(self.sdk.add_any_connection(f"udpin://127.0.0.1:{port}")) == 0
            self.system = self.sdk.first_autopilot(10.0)
            assert self.system is not None, "MAVSDK did not discover the vehicle"
            self.tel, self.action = Telemetry(self.system), Action(self.system)
            _until(lambda: self.tel.health().is_global_position_ok, 5.0, "a global position")
            assert self.tel.armed() is False and self.tel.in_air() is False
        except BaseException:
            self.close()                  # nothing left running when the set-up fails
            raise

    @property
    def ep(self):
        return self.vehicle.endpoints[0]

    def sim_wait(self, seconds: float) -> None:
        """The examples' asyncio.sleep, in the vehicle's time: until its clock has run on."""
        fleet = self.vehicle.host.fleet
        end = fleet.time_s + seconds
        _until(lambda: fleet.time_s >= end, 5.0 + 2.0 * seconds, f"{seconds} s simulated")

    def landed_and_disarmed(self, limit_s: float):
        """in_air turns false, then the vehicle disarms itself; the landing it flew."""
        _until(lambda: self.tel.in_air() is False, limit_s, "in_air false")
        _until(lambda: self.tel.armed() is False, limit_s, "disarmed")
        ld = self.ep.control.nav.landing
        assert ld is not None and ld.touchdown_ne is not None
        assert not ld.crashed and not self.ep.control.crashed
        assert 0.0 < ld.touchdown_sink_mps < GEAR_SINK_LIMIT_MPS
        assert self.ep.counters["handler_errors"] == 0
        return ld

    def close(self) -> None:
        self.sdk.destroy()
        self.vehicle.stop()
        self.gcs.close()
