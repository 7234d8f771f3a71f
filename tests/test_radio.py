"""The radio model (companion.radio): token bucket, loss, latency, what a receiver saw,
and the [radio] table, with numbers worked out by hand."""
from __future__ import annotations

import math

import numpy as np
import pytest

from companion.radio import (
    CLASSES,
    HoldQueue,
    LossMeter,
    RadioPort,
    Shaper,
    link_fate,
    load_radio,
    merge_seen,
    seen,
    share_Bps,
)
from messages.config import ConfigError, Section


def test_token_bucket_sends_waits_and_drops_by_hand():
    # 1000 B/s, 100 B of depth, 500 B of queue: full at t = 0.
    b = Shaper(1000.0, 100.0, 500.0)
    assert b.offer(0.0, 100) == 0.0           # paid from the bucket, now empty
    assert b.offer(0.0, 100) == pytest.approx(0.1)    # 100 B to accrue at 1000 B/s
    assert b.offer(0.0, 300) == pytest.approx(0.4)    # 100 ahead + its own 300
    assert b.offer(0.0, 200) == pytest.approx(0.6)    # 400 ahead (<= 500) + its 200
    assert b.offer(0.0, 1) is None            # 600 B ahead > the 500 B queue: lost
    # At 0.7 s the 600 B of debt are paid and 100 B accrued: the bucket is full again.
    assert b.offer(0.7, 100) == 0.0
    assert b.offer(0.7, 1) == pytest.approx(0.001)
    # Idle for 10 s: the bucket holds its depth, not 10 s of budget.
    b.offer(10.0, 0)
    assert b.tokens_B == pytest.approx(100.0)


def test_token_bucket_throughput_is_its_rate():
    # 100 B frames at 50 Hz (5000 B/s offered) into 1000 B/s for 10 s: what passes is
    # the depth (100 B), plus 1000 B/s over the 9.98 s from the first frame to the
    # last, plus the debt at the end. A frame goes while at most 500 B wait ahead, and
    # 20 B accrue between two offers, so the debt after the last one admitted is
    # 580..600 B, and after the last offer 480..600 B: 10 560..10 680 B, i.e. 106
    # frames of 100 B (105.6..106.8).
    b = Shaper(1000.0, 100.0, 500.0)
    waits = [b.offer(k / 50.0, 100) for k in range(500)]
    sent = [w for w in waits if w is not None]
    assert len(sent) == 106
    assert max(sent) <= 0.6 + 1e-9            # 500 B ahead and its own 100 at most
    # A slower offer than the rate passes whole, without waiting: 10 frames/s of 50 B.
    b = Shaper(1000.0, 100.0, 500.0)
    assert all(b.offer(k / 10.0, 50) == 0.0 for k in range(100))


def test_a_clock_that_steps_back_accrues_nothing():
    b = Shaper(1000.0, 100.0, 500.0)
    b.offer(5.0, 100)
    assert b.offer(4.0, 50) == pytest.approx(0.05)    # no tokens came from going back
    assert b.offer(5.05, 0) == 0.0                    # ... nor from coming back to 5.0


def test_link_loss_is_its_fraction_and_seeded():
    n = 20_000
    rng = np.random.default_rng([7, 3])
    fates = [link_fate(rng, 0.2, 0.150, 0.005) for _ in range(n)]
    lost = sum(f is None for f in fates) / n
    # Binomial: sigma = sqrt(0.2 * 0.8 / 20000) = 0.0028; 4 sigma.
    assert abs(lost - 0.2) < 4 * math.sqrt(0.2 * 0.8 / n)
    again = [link_fate(np.random.default_rng([7, 3]), 0.2, 0.150, 0.005) for _ in range(1)]
    assert again[0] == fates[0]
    other = [link_fate(np.random.default_rng([8, 3]), 0.2, 0.150, 0.005) for _ in range(50)]
    assert other != fates[:50]


def test_link_latency_is_uniform_about_its_mean():
    n = 20_000
    rng = np.random.default_rng(1)
    delays = np.array([link_fate(rng, 0.0, 0.150, 0.050) for _ in range(n)])
    assert delays.min() >= 0.100 and delays.max() <= 0.200      # 150 +- 50 ms
    # U(100, 200) ms: mean 150 ms, sigma 100 / sqrt(12) = 28.9 ms; mean's sigma 0.2 ms.
    assert abs(delays.mean() - 0.150) < 4 * 0.0289 / math.sqrt(n)
    assert abs(delays.std() - 0.100 / math.sqrt(12)) < 0.001
    # No jitter, no loss: exactly the latency.
    assert link_fate(rng, 0.0, 0.150, 0.0) == 0.150


def test_hold_queue_releases_by_arrival():
    q = HoldQueue()
    q.push(0.3, "a")
    q.push(0.1, "b")
    q.push(0.2, "c")
    assert q.due(0.05) == []
    assert q.due(0.15) == ["b"]
    assert q.due(0.3) == ["c", "a"]
    assert len(q) == 0


def test_loss_meter_counts_gaps_late_arrivals_and_ages():
    m = LossMeter()
    for seq, age in ((1, 0.10), (2, 0.15), (4, 0.20), (5, 0.15), (8, 0.10)):
        m.took(3, seq, age)
    assert (m.lost, m.heard) == (3, 5)        # 3 missing, 6 and 7
    m.took(3, 7, 0.30)                        # 7 came late: not lost after all
    assert (m.lost, m.heard) == (2, 6)
    assert m.loss == pytest.approx(2 / 8)
    assert m.age_mean_ms == pytest.approx(1000 * (0.1 + 0.15 + 0.2 + 0.15 + 0.1 + 0.3) / 6)
    m.took(3, 8 + 100, 0.1)                   # 99 missing in a row: out of hearing, not loss
    assert m.lost == 2
    m.took(4, 1, math.nan)                    # no clock yet: counted, not aged
    assert m.heard == 8 and m.age_ms_sum == 1100


def test_radio_port_seed_is_the_scenarios_and_the_links():
    r = load_radio(Section({"class": "wifi_mesh", "drop": 0.5, "seed": 4}, "s.radio"), 5)
    a, b, c = RadioPort(r, 2), RadioPort(r, 2), RadioPort(r, 3)
    # The link 3 -> 2 is default_rng([4, 2, 3]) wherever it is made; 2 -> 3 is another.
    want = np.random.default_rng([4, 2, 3]).random(5).tolist()
    assert a.link_rng(3).random(5).tolist() == b.link_rng(3).random(5).tolist() == want
    assert c.link_rng(2).random(5).tolist() != want
    assert a.link_rng(5).random(5).tolist() != want


def test_a_links_fates_do_not_depend_on_the_other_peers():
    # Receiver 2 hears 40 states from 3, alone, then interleaved with 40 from 4 and 5:
    # with 50 % loss, 3's states that get through (and their delays) are the same.
    r = load_radio(Section({"class": "wifi_mesh", "drop": 0.5, "latency_ms": 100.0,
                            "jitter_ms": 50.0, "seed": 9}, "s.radio"), 5)

    def heard_from_3(senders):
        port = RadioPort(r, 2)
        for k in range(40):
            for s in senders:
                port.hear(k * 0.04, s, (s, k))
        held = [(k, arrival) for arrival, _, (s, k) in port.rx_held._heap if s == 3]
        return sorted(held)

    alone, mixed = heard_from_3([3]), heard_from_3([4, 3, 5])
    assert alone == mixed and 0 < len(alone) < 40
    assert all(0.05 <= t - 0.04 * k <= 0.15 + 1e-9 for k, t in alone)   # 100 +- 50 ms


def test_classes_shares_by_hand():
    wifi, sik = CLASSES["wifi_mesh"], CLASSES["sik_57k6"]
    # 6 Mbit/s, half of it payload: 375 000 B/s shared; a fifth each in a V of five.
    assert share_Bps(wifi, 5) == pytest.approx(75_000.0)
    # SiK: 64 kbit/s of air = 8000 B/s shared, 1600 B/s each of five; alone, the
    # 57 600 baud port (10 bits a byte) caps it at 5760 B/s.
    assert share_Bps(sik, 5) == pytest.approx(1600.0)
    assert share_Bps(sik, 1) == pytest.approx(5760.0)


def test_radio_table_defaults_and_overrides():
    assert load_radio(Section({}, "s.radio"), 5) is None
    assert load_radio(Section({"class": "ideal"}, "s.radio"), 5) is None
    r = load_radio(Section({"class": "wifi_mesh", "drop": 0.2, "latency_ms": 150.0}, "s.radio"), 5)
    assert (r.drop, r.latency_s, r.jitter_s) == (0.2, 0.150, 0.005)
    assert r.bandwidth_Bps == pytest.approx(75_000.0) and r.seed == 0
    r = load_radio(Section({"class": "sik_57k6", "latency_ms": 20.0}, "s.radio"), 5)
    assert r.jitter_s == pytest.approx(0.020)    # the class's 65 ms, capped at the latency
    assert r.as_dict()["class"] == "sik_57k6"


@pytest.mark.parametrize("table, words", [
    ({"class": "lora"}, "radio.class = 'lora': expected one of ideal, wifi_mesh, sik_57k6"),
    ({"class": "wifi_mesh", "drop": 1.0}, "radio.drop = 1.0: expected a fraction in [0, 1)"),
    ({"class": "wifi_mesh", "drop": -0.1}, "radio.drop = -0.1: expected a number >= 0"),
    ({"class": "wifi_mesh", "latency_ms": 10.0, "jitter_ms": 20.0},
     "radio.jitter_ms = 20.0: expected <= latency_ms = 10.0"),
    ({"class": "sik_57k6", "bandwidth_Bps": 10.0}, "radio.bandwidth_Bps = 10.0: expected a number >= 100"),
    ({"class": "wifi_mesh", "seed": -1}, "radio.seed = -1: expected an integer"),
    ({"class": "wifi_mesh", "loss": 0.2}, "radio: unknown key(s) loss"),
    ({"class": "ideal", "drop": 0.2}, "radio: unknown key(s) drop"),
    ({"drop": 0.2}, "radio.class: missing"),
])
def test_bad_radio_tables_name_the_key(table, words):
    with pytest.raises(ConfigError, match=None) as e:
        load_radio(Section(table, "s.radio"), 5)
    assert words in str(e.value)


def test_seen_sums_the_companions_counters():
    c = {2: {"radio_lost": 20, "radio_heard": 80, "radio_age_ms_sum": 80 * 160,
             "radio_tx_dropped": 0, "radio_link_lost": 18},
         3: {"radio_lost": 30, "radio_heard": 70, "radio_age_ms_sum": 70 * 150,
             "radio_tx_dropped": 2, "radio_link_lost": 25}}
    s = seen(c)
    assert s["loss"] == pytest.approx(50 / 200)
    assert s["age_mean_ms"] == pytest.approx((80 * 160 + 70 * 150) / 150)
    assert s["vehicles"]["2"]["loss"] == pytest.approx(0.2) and s["tx_dropped"] == 2
    assert seen({})["loss"] is None
    # 43 of the 50 missing were the link's draws, 7 the bus's own: 21.5 % + 3.5 % = 25 %.
    assert s["link_loss"] == pytest.approx(43 / 200) and s["bus_loss"] == pytest.approx(7 / 200)
    # Two hosts, one vehicle each: the swarm's as if one launcher had read both.
    one, two = seen({2: c[2]}), seen({3: c[3]})
    merged = merge_seen([one, two])
    assert merged["loss"] == pytest.approx(0.25) and merged["lost"] == 50
    assert merged["age_mean_ms"] == pytest.approx(s["age_mean_ms"])
    assert merged["link_lost"] == 43 and merged["bus_loss"] == pytest.approx(7 / 200)


def test_a_radio_is_refused_in_lockstep_and_a_bad_one_names_its_key(tmp_path, capsys):
    from repo_support import REPO

    from swarm.cli import main
    config = REPO / "configs" / "faults" / "paper_v5_field_radio.toml"
    assert main(["run", str(config), "--lockstep", "--out", str(tmp_path / "a"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "radio.class = 'wifi_mesh': the radio is modelled in distributed runs only" in err
    assert "Traceback" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text(config.read_text().replace("drop = 0.2 ", "drop = 1.5 "))
    assert main(["run", str(bad), "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "radio.drop = 1.5: expected a fraction in [0, 1)" in err and "Traceback" not in err
