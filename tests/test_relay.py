"""``octo-relay`` (sim_bridge/relay.py) on its own: the impairment decisions of the pure
decision object (seeded, at their rates, reordering, delay, a cut link), the fault
spec and the command line's refusals.  The relay on real UDP sockets and the flights
through it are in test_relay_flights.py."""

import math
import re
import socket

import numpy as np
import pytest
from conftest import binomial_bounds

from octo_common.sitl_config import load_sitl
from sim_bridge import relay as relay_module
from sim_bridge.relay import (
    FaultSpec,
    Impairment,
    LinkImpairment,
    parse_fault_spec,
)

SITL = load_sitl()
def feed(link: LinkImpairment, n: int, spacing_s: float = 0.001, start: float = 0.0):
    """Push datagrams 0..n-1 (their index as 4 bytes) ``spacing_s`` apart, running the
    clock through every due time in between; returns [(send time, index)]."""
    out = []

    def run_until(t):
        while True:
            nxt = link.next_time()
            if nxt is None or nxt > t:
                return
            out.extend((nxt, int.from_bytes(d, "little")) for d in link.due(nxt))

    for i in range(n):
        now = start + i * spacing_s
        run_until(now)
        link.push(i.to_bytes(4, "little"), now)
    run_until(math.inf)
    return out


class Draws:
    """A stand-in for the Generator that returns the given uniform draws, four per
    datagram (loss, duplication, reordering, jitter): a chosen sequence of decisions."""

    def __init__(self, rows):
        self.rows = list(rows)

    def random(self, n):
        assert n == relay_module.DRAWS_PER_DATAGRAM
        return np.array(self.rows.pop(0), dtype=float)


KEEP = [0.9, 0.9, 0.9, 0.0]          # not dropped, not duplicated, not held
HOLD = [0.9, 0.9, 0.0, 0.0]          # held back for reordering


# ------------------------------------------------------------ the decisions alone
def test_the_same_seed_gives_the_same_decisions_and_another_seed_others():
    imp = Impairment(loss=0.2, duplicate=0.05, reorder=0.05, delay_s=0.01, jitter_s=0.005)
    a = feed(LinkImpairment(imp, np.random.default_rng(7)), 3000)
    b = feed(LinkImpairment(imp, np.random.default_rng(7)), 3000)
    c = feed(LinkImpairment(imp, np.random.default_rng(8)), 3000)
    assert a == b
    assert [i for _, i in a] != [i for _, i in c]


def test_observed_rates_are_within_binomial_bounds():
    n = 20000
    imp = Impairment(loss=0.2, duplicate=0.05, reorder=0.05)
    link = LinkImpairment(imp, np.random.default_rng(20240601))
    out = feed(link, n)
    c = link.counters
    assert c.received == n and c.forwarded + c.dropped == n
    lo, hi = binomial_bounds(n, imp.loss)
    assert lo <= c.dropped <= hi
    lo, hi = binomial_bounds(c.forwarded, imp.duplicate)
    assert lo <= c.duplicated <= hi
    held = c.reordered + c.held_expired
    lo, hi = binomial_bounds(c.forwarded, imp.reorder)
    assert lo <= held <= hi
    # every datagram passed on is sent once, a duplicated one twice; nothing else
    sent = np.bincount([i for _, i in out], minlength=n)
    assert c.sent == len(out) == c.forwarded + c.duplicated
    assert np.sum(sent == 0) == c.dropped and np.sum(sent == 2) == c.duplicated
    assert link.pending() == 0


def test_a_held_datagram_is_sent_right_after_the_next_one():
    link = LinkImpairment(Impairment(reorder=0.5), Draws([HOLD, KEEP, KEEP]))
    link.push(b"a", 0.000)
    assert link.due(0.000) == [] and link.pending() == 1
    link.push(b"b", 0.001)
    assert link.due(0.001) == [b"b", b"a"]
    link.push(b"c", 0.002)
    assert link.due(0.002) == [b"c"]
    assert link.counters.reordered == 1 and link.counters.held_expired == 0


def test_reordering_moves_each_held_datagram_behind_its_successor():
    n = 5000
    link = LinkImpairment(Impairment(reorder=0.3), np.random.default_rng(3))
    order = [i for _, i in feed(link, n)]
    assert sorted(order) == list(range(n))                 # a permutation: nothing lost
    late = {i for k, i in enumerate(order) if i < max(order[:k], default=-1)}
    assert len(late) == link.counters.reordered > 0.25 * n
    expected, waiting = [], []                             # each held one after the next
    for i in range(n):                                     # datagram that is not held
        if i in late:
            waiting.append(i)
        else:
            expected += [i, *waiting]
            waiting = []
    assert order == expected + waiting


def test_nothing_is_held_for_ever():
    hold = 0.020
    link = LinkImpairment(Impairment(reorder=1.0, hold_s=hold), np.random.default_rng(1))
    for i in range(10):                                    # every one held, no successor
        link.push(bytes([i]), i * 0.001)
    assert link.due(0.0195) == []
    assert link.next_time() == pytest.approx(hold)
    out = feed_clock(link, 0.1)
    assert [d[0] for _, d in out] == list(range(10))
    assert [t for t, _ in out] == pytest.approx([hold + i * 0.001 for i in range(10)])
    assert link.counters.held_expired == 10 and link.counters.reordered == 0
    assert link.pending() == 0 and link.next_time() is None


def feed_clock(link: LinkImpairment, until: float):
    """Run the clock through every due time up to ``until``: [(time, datagram)]."""
    out = []
    while (nxt := link.next_time()) is not None and nxt <= until:
        out.extend((nxt, d) for d in link.due(nxt))
    return out


def test_delay_and_jitter_are_respected():
    delay, jitter, n = 0.030, 0.010, 4000
    link = LinkImpairment(Impairment(delay_s=delay, jitter_s=jitter),
                          np.random.default_rng(5))
    out = feed(link, n)
    lateness = np.array([t - i * 0.001 for t, i in out])
    assert len(out) == n and link.counters.delayed == n
    assert np.all(lateness >= delay - 1e-12) and np.all(lateness <= delay + jitter + 1e-12)
    # the jitter is spread over its range (uniform: each tenth holds about n / 10)
    counts = np.histogram(lateness, bins=10, range=(delay, delay + jitter))[0]
    lo, hi = binomial_bounds(n, 0.1)
    assert np.all(counts >= lo) and np.all(counts <= hi)


def test_a_held_datagram_keeps_its_delay_and_never_passes_its_releaser():
    link = LinkImpairment(Impairment(reorder=0.5, delay_s=0.010, jitter_s=0.010),
                          Draws([[0.9, 0.9, 0.0, 0.0], [0.9, 0.9, 0.9, 1.0]]))
    link.push(b"held", 0.000)                  # its delay 10 ms
    link.push(b"next", 0.005)                  # its delay 20 ms: due at 25 ms
    out = feed_clock(link, 1.0)
    assert out == [(pytest.approx(0.025), b"next"), (pytest.approx(0.025), b"held")]


def test_a_cut_link_drops_everything_and_is_counted():
    link = LinkImpairment(Impairment(), np.random.default_rng(1))
    link.push(b"before", 0.0)
    link.cut = True
    for i in range(5):
        link.push(b"x", 0.001 * (i + 1))
    link.cut = False
    link.push(b"after", 0.01)
    assert link.due(0.01) == [b"before", b"after"]
    assert link.counters.dropped == link.counters.cut == 5


@pytest.mark.parametrize("kwargs, message", [
    ({"loss": 1.5}, "loss: expected a probability in 0..1"),
    ({"duplicate": -0.1}, "duplicate: expected a probability"),
    ({"reorder": math.nan}, "reorder: expected a probability"),
    ({"delay_s": math.inf}, "delay_s: expected 0..60 s"),
    ({"hold_s": 0.0}, "hold_s: must be > 0"),
])
def test_impairments_are_validated(kwargs, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        Impairment(**kwargs)


def test_the_fault_spec_parses_and_refuses_clearly():
    spec = parse_fault_spec("loss=0.2,dup=0.05,reorder=0.05,delay_ms=10,jitter_ms=4,seed=3")
    assert spec == FaultSpec(Impairment(loss=0.2, duplicate=0.05, reorder=0.05,
                                        delay_s=0.010, jitter_s=0.004), seed=3)
    for text, message in [
        ("loss=0.2,drop=0.1", "unknown key 'drop'"),
        ("loss=2", "loss: expected a probability in 0..1, got 2.0"),
        ("loss=nan", "loss: expected a finite number"),
        ("loss=abc", "loss: expected a number, got 'abc'"),
        ("delay_ms=-5", "delay_ms: expected 0..60000 ms"),
        ("loss", "expected KEY=VALUE items"),
        ("loss=0.1,loss=0.2", "loss given twice"),
        ("seed=-1", "seed: must be >= 0"),
    ]:
        with pytest.raises(ValueError, match=re.escape(message)):
            parse_fault_spec(text)


@pytest.mark.parametrize("argv, message", [
    (["--listen", "0", "--to", "127.0.0.1:5000", "--loss", "1.01"],
     "argument --loss: expected a probability in 0..1, got '1.01'"),
    (["--listen", "0", "--to", "127.0.0.1:5000", "--up-dup", "inf"],
     "argument --up-dup: expected a probability in 0..1, got 'inf'"),
    (["--listen", "0", "--to", "127.0.0.1:5000", "--down-delay-ms", "-1"],
     "argument --down-delay-ms: expected milliseconds in 0..60000, got '-1'"),
    (["--listen", "0", "--to", "127.0.0.1:5000", "--hold-ms", "0"],
     "argument --hold-ms: expected milliseconds > 0, got '0'"),
    (["--listen", "0", "--to", "127.0.0.1:0"], "argument --to: expected a server port"),
    (["--listen", "70000", "--to", "127.0.0.1:5000"], "argument --listen: expected a port"),
    (["--to", "127.0.0.1:5000"], "the following arguments are required: --listen"),
])
def test_bad_arguments_are_one_line_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        relay_module.main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and message in err


def test_a_port_in_use_is_one_error_line(capsys):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        code = relay_module.main(["--listen", str(taken.getsockname()[1]),
                                  "--to", "127.0.0.1:5000"])
    finally:
        taken.close()
    err = capsys.readouterr().err
    assert code == 1
    assert err.count("\n") == 1 and "cannot listen on 127.0.0.1:" in err \
        and "in use" in err


def test_octo_sitl_refuses_a_bad_fault_spec(capsys):
    from sim_bridge import sitl
    with pytest.raises(SystemExit) as exc:
        sitl.main(["--sim-link-faults", "loss=0.2,jitter=5"])
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert err.count("\n") == 1 and "argument --sim-link-faults: unknown key 'jitter'" in err


# ------------------------------------------------------------ the relay on sockets
