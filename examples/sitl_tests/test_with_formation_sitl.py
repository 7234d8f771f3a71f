"""Testing your own MAVLink code against formation-sitl: examples of the pytest plugin
that formation-flight installs (fixtures formation_sitl, formation_zenoh, formation_run).

Run with ``python -m pytest examples/sitl_tests`` in any environment where the package is
installed; nothing here imports the repository. The expected numbers come from the
scenario, not from a run: the generated vehicles start 100 m up, 50 m apart east-west
(vehicle K at east 50 (K - 1) m), flying north at 15 m/s, in hold.
"""
import subprocess
import sys

from pymavlink import mavutil

from formation_testing import wait_message

PX4_OFFBOARD = 6 << 16                      # PX4 custom_mode: main mode 6 in bits 16..23


def test_a_vehicle_streams_where_it_flies(formation_sitl):
    # gps="ideal": exact positions, for the exact numbers below. By default the SITL's
    # GNSS errs as a standard receiver's does (metres; formation-flight's docs/sitl.md).
    sitl = formation_sitl(vehicles=2, firmware="px4", speedup=2.0, gps="ideal")
    conn = sitl.connect(sysid=2)            # listens on vehicle 2's companion port
    first = wait_message(conn, "LOCAL_POSITION_NED")
    msg = wait_message(conn, "LOCAL_POSITION_NED",
                       cond=lambda m: m.time_boot_ms > first.time_boot_ms + 2000)
    # As on a real aircraft, LOCAL_POSITION_NED is about the vehicle's own home (the
    # ground below its start) and time_boot_ms counts from its own boot: north at 15 m/s,
    # 100 m up, on its own start's meridian.
    dt_s = (msg.time_boot_ms - first.time_boot_ms) / 1000.0
    assert abs(msg.x - first.x - 15.0 * dt_s) < 1.0
    assert abs(msg.y) < 0.5 and abs(msg.z + 100.0) < 1.0
    assert conn.target_system == 2          # from its HEARTBEAT


def test_offboard_acceleration_setpoints_turn_the_vehicle(formation_sitl):
    sitl = formation_sitl(vehicles=1, speedup=2.0)
    conn = sitl.connect(sysid=1)
    east = 2.0                              # m/s^2 to the east while flying north: a right turn

    def setpoint():
        conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, 0x0C3F, 0, 0, 0, 0, 0, 0,
            0.0, east, 0.0, 0, 0)

    setpoint()                              # PX4's rule: the stream first, then OFFBOARD
    conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0,
                               mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0)
    ack = wait_message(conn, "COMMAND_ACK",
                       cond=lambda m: m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    start = wait_message(conn, "LOCAL_POSITION_NED")
    # 2 m/s^2 east for 4 s simulated is 8 m/s of east speed less the bank-up lag.
    while True:
        setpoint()                          # keep it flowing, or the vehicle holds again
        msg = wait_message(conn, ["LOCAL_POSITION_NED", "HEARTBEAT"])
        if msg.get_type() == "HEARTBEAT":
            assert msg.custom_mode == PX4_OFFBOARD
        elif msg.time_boot_ms >= start.time_boot_ms + 4000:
            break
    assert msg.vy > 4.0 and msg.y > start.y


def test_a_companion_joins_the_bus_and_publishes_its_vehicle(formation_sitl, formation_zenoh):
    sitl = formation_sitl(scenario="paper_v5")    # a bundled scenario: its five starts
    bus = formation_zenoh()                       # listens on a free loopback port
    companion = subprocess.Popen(
        [sys.executable, "-m", "companion.cli", "--sysid", "1", "--config", "paper_v5",
         "--mavlink", f"udpin:127.0.0.1:{sitl.ports[1].companion}", "--quiet",
         *bus.companion_args])
    try:
        state = bus.wait_state("paper_v5", sysid=1, timeout_s=30.0)
        # B1 starts at north 0, east 100, 100 m up (configs/paper_v5.toml).
        assert abs(state.pos_ned_m[1] - 100.0) < 1.0 and abs(state.pos_ned_m[2] + 100.0) < 2.0
        assert bus.wait_alive("paper_v5", [1]) >= {1}
    finally:
        companion.terminate()
        companion.wait(10)


def test_the_paper_v_meets_its_criteria(formation_run):
    result = formation_run("paper_v5", lockstep=True)
    assert result.passed, result.output
    b2 = result.metrics["followers"]["B2"]
    assert abs(b2["distance_mean_m"] - 10.0) < 0.5        # d_e = 10 m
    assert abs(b2["azimuth_mean_deg"] - 20.0) < 2.0       # Az_c = +20 deg
    assert (result.run_dir / "vehicle_1.tlog").is_file()
