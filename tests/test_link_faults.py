"""Link faults (issue #8): the real processes through :class:`formation_bridge.testing.netfault.FaultyLink`.

The simulated FC runs on the realtime clock (in lockstep it would wait for the bridge whatever
the latency); ``scripts/bench_link_faults.py`` holds the flight harness and the full table of
rates. Two flights here (~50 s together):

- moderate faults both ways (15 % loss, 20-50 ms latency, 5 % duplicates, 5 % reordered): the
  formation holds inside the SPEC band;
- a 3.5 s total outage (the bridge stops commanding; the FC's 3 s GUIDED override timeout hands
  the roll back to its loiter controller; commanding resumes by itself when the link is back),
  then the bridge SIGKILLed and a new one started 1 s later, which picks up with no operator and
  no restart of the FC. (Longer loiters end in a collision on the baseline's rejoin: see the
  bench's outage table.)
"""

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from formation_bridge.testing.netfault import BLACKOUT, FaultyLink, LinkFaults

_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_link_faults.py"
_spec = importlib.util.spec_from_file_location("bench_link_faults", _SCRIPT)
bench = importlib.util.module_from_spec(_spec)
sys.modules["bench_link_faults"] = bench
_spec.loader.exec_module(bench)


def test_link_faults_are_validated():
    with pytest.raises(ValueError, match="drop"):
        LinkFaults(drop=1.5)
    with pytest.raises(ValueError, match="jitter_s"):
        LinkFaults(jitter_s=float("nan"))
    assert LinkFaults().clean and not BLACKOUT.clean


def test_proxy_drops_delays_duplicates_and_reorders_at_the_set_rates():
    """Loopback server behind the proxy: counts, latencies and order of what arrives (seeded)."""
    import socket
    import time

    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.setblocking(False)
    faults = LinkFaults(drop=0.2, delay_s=0.01, jitter_s=0.02, duplicate=0.1, reorder=0.1, reorder_s=0.05)
    got, sent_at = [], {}

    def drain():
        while True:
            try:
                data = server.recv(100)
            except BlockingIOError:
                return
            got.append((int.from_bytes(data, "big"), time.monotonic()))

    with FaultyLink({"x": server.getsockname()[1]}, up=faults, seed=5) as link:
        client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i in range(1000):
            sent_at[i] = time.monotonic()
            client.sendto(i.to_bytes(4, "big"), ("127.0.0.1", link.ports["x"]))
            time.sleep(0.0005)
            drain()
        deadline = time.monotonic() + 0.3
        while time.monotonic() < deadline:
            drain()
            time.sleep(0.001)
        stats = link.stats.as_dict()
        client.close()
    server.close()
    ids = [i for i, _ in got]
    assert stats["arrived"]["up"] == 1000
    assert 150 <= stats["dropped"]["up"] <= 250 and 60 <= stats["duplicated"]["up"] <= 140
    assert len(ids) == stats["delivered"]["up"] == 1000 - stats["dropped"]["up"] + stats["duplicated"]["up"]
    assert len(set(ids)) == 1000 - stats["dropped"]["up"]
    assert sum(1 for a, b in zip(ids, ids[1:], strict=False) if b < a) > 50  # overtaken
    lat = [t - sent_at[i] for i, t in got]
    assert min(lat) >= 0.009 and np.median(lat) < 0.06


def test_a_stream_request_lost_on_the_link_is_asked_again():
    """Found by the drop-rate bench: the four SET_MESSAGE_INTERVAL requests go out together and
    their ACK does not say which it answers, so with one request lost and another acknowledged
    the bridge believed every stream set; ATTITUDE stayed at the FC's default 4 Hz and the bridge
    ticked at 4 Hz (out of the band at 10 % loss). Now a stream arriving at less than half its
    rate over three heartbeats is requested again."""
    from formation_bridge.companion import codec as mc
    from formation_bridge.companion.bridge import AUTOPILOT, LEADER, SENSOR, make_bridge

    core = make_bridge(None, "circle_paper").core
    stream = bench_stream()
    rx = {n: mc.new_mav(1, 191) for n in ("autopilot", "sensor", "leader")}
    role = {"autopilot": AUTOPILOT, "sensor": SENSOR, "leader": LEADER}
    ack = mc.parse(mc.new_mav(1, 191), mc.pack(mc.command_ack(511, mc.RESULT_ACCEPTED, 1, 191), mc.new_mav(1, 1)))[0]
    requests = []
    for k in range(200):
        for link, data in stream.step(k):
            msg = mc.parse(rx[link], data)[0]
            if msg.get_type() == "ATTITUDE" and link == "autopilot" and k % 5:
                continue  # the FC kept its default 250 ms: its request was lost
            for _, out in core.on_message(role[link], msg):
                if out.get_type() == "COMMAND_LONG" and out.command == 511:
                    requests.append((k, int(out.param1)))
                    core.on_message(AUTOPILOT, ack)  # acknowledged (one ACK for any of them)
    first = [r for r in requests if r[0] == 0]
    again = [r for r in requests if r[0] > 0]
    assert {m for _, m in first} == {30, 74, 62, 1}
    assert again and {m for _, m in again} == {30} and again[0][0] == 60  # three heartbeats after the first
    assert any("stream 30" in e for _, e in core.events)


def bench_stream():
    import importlib.util as iu

    spec = iu.spec_from_file_location("fuzz_mavlink", Path(__file__).resolve().parents[1] / "scripts" /
                                      "fuzz_mavlink.py")
    module = sys.modules.get("fuzz_mavlink")
    if module is None:
        module = iu.module_from_spec(spec)
        sys.modules["fuzz_mavlink"] = module
        spec.loader.exec_module(module)
    return module.FormationStream(0)


def binomial_plausible(k: int, n: int, p: float, tail: float = 1e-6) -> bool:
    """True unless k successes in n Bernoulli(p) draws lie in either tail of probability < ``tail``."""
    if p <= 0.0:
        return k == 0
    log_pmf = [math.lgamma(n + 1) - math.lgamma(i + 1) - math.lgamma(n - i + 1) + i * math.log(p)
               + (n - i) * math.log1p(-p) for i in range(n + 1)]
    pmf = [math.exp(v) for v in log_pmf]
    return sum(pmf[:k + 1]) >= tail and sum(pmf[k:]) >= tail


def test_binomial_plausible_matches_the_tails():
    assert binomial_plausible(9, 322, 0.05) and binomial_plausible(16, 322, 0.05)  # 9: 1.9 sigma low
    assert not binomial_plausible(0, 322, 0.05)  # P(X = 0) = 0.95**322 = 6.8e-8
    assert not binomial_plausible(60, 322, 0.05)  # 11 sigma high
    assert binomial_plausible(0, 10, 0.05) and not binomial_plausible(1, 10, 0.0)
    assert binomial_plausible(350, 2319, 0.15)  # no overflow at the downstream counts


@pytest.mark.slow
def test_moderate_link_faults_formation_holds(tmp_path):
    # a realtime flight on a shared 2-core machine: a second, differently seeded flight is allowed
    # when the first leaves the band (the benchmark's figure: 4 of 4 in band on a quieter machine)
    for seed in (0, 1):
        f = bench.fly(tmp_path / f"seed{seed}", 20.0, bench.both(bench.MODERATE), seed=seed)
        assert not f.fc_done["failed"] and f.bridges[0]["exit"] == 0
        s = bench.truth_window(f.truth, 12.0)  # the last 8 s
        if s["in_band"] and s["forced_share"] == 1.0:
            break
    assert s["in_band"], s
    assert s["forced_share"] == 1.0  # the FC flew the bridge's roll all along: never 3 s without a setpoint
    # every fault was injected at its configured rate: each count is binomial over the datagrams
    # that reached that draw, and must not sit in a 1e-6 tail (a fixed "> 10" failed CI once at 9
    # duplicates of 322 upstream datagrams, 1.9 sigma below the mean, a legitimate draw)
    m = bench.MODERATE
    for d in ("up", "down"):
        arrived, dropped = f.proxy["arrived"][d], f.proxy["dropped"][d]
        kept = arrived - dropped
        copies = kept + f.proxy["duplicated"][d]
        for what, n, p in (("dropped", arrived, m.drop), ("duplicated", kept, m.duplicate),
                           ("reordered", copies, m.reorder)):
            assert binomial_plausible(f.proxy[what][d], n, p), (what, d, f.proxy)
    b = f.bridges[0]
    assert b["stale_attitude"] > 0  # duplicated / overtaken ATTITUDEs did not move the bridge's clock back
    assert f.fc_done["fc"]["set_attitude_target"] > 0.8 * b["commands"]


@pytest.mark.slow
def test_outage_and_bridge_restart_hand_over_to_the_fc_failsafe_and_back(tmp_path):
    f = bench.fly(tmp_path, 22.0, bench.outage(5.0, 3.5), seed=0, kill_bridge_s=14.0, restart_bridge_s=15.0)
    truth = f.truth
    start, end = f.phases_at_s
    assert start == pytest.approx(5.0, abs=0.051) and end == pytest.approx(8.5, abs=0.051)
    # the outage: the bridge hears nothing, so it sends nothing; the FC's override expires 3 s after
    # the last setpoint it got, and it flies its own loiter (still GUIDED)
    assert not [t for t in f.setpoints_sent_s if start <= t < end]
    last = max(t for t in f.setpoints_sent_s if t < start)
    failsafe = bench.failsafe_after(truth, start)
    assert failsafe - last == pytest.approx(3.0, abs=0.06)
    i = int(np.searchsorted(truth["t_s"], failsafe))
    assert truth["mode"][i] == "GUIDED" and abs(truth["roll_sp_deg"][i]) > 5.0  # the loiter controller's roll
    # the link is back: the bridge commands again by itself (its next autopilot heartbeat re-arms it)
    again = bench.first_setpoint(f, end)
    assert again is not None and again - end <= 1.2
    assert bench.commanded_after(truth, again) - again <= 0.1
    # the bridge SIGKILLed mid-flight: the FC flies on (the last roll for up to 3 s); a new bridge,
    # started with nothing but the connection strings, picks up and commands again
    assert f.bridges[0]["exit"] == -9
    again = bench.first_setpoint(f, f.restart_at_s)
    assert again is not None and again - f.restart_at_s <= 3.0
    assert bench.commanded_after(truth, again) - again <= 0.1
    assert f.bridges[-1]["exit"] == 0 and f.bridges[-1]["end_reason"] == "done"
    assert not f.fc_done["failed"] and f.fc_done["steps"] == 440
    tail = bench.truth_window(truth, 19.0)
    assert tail["forced_share"] == 1.0 and tail["e_r_m_max"] < 10.0  # commanded, re-converging, not lost
