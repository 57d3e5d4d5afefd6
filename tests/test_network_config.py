"""The [network] specification: what a configuration may say, and the one-line errors (exit 2)
for what it may not."""

import subprocess
import sys

import pytest

from heli_sym import config
from heli_sym.control.networks import NetworkSpec
from heli_sym.errors import ConfigError
from heli_sym.model.signals import SIGNALS


def test_named_configurations_specify_their_networks():
    d, p, s = (config.load_config(n).networks for n in ("default", "printed", "sincos"))
    assert d.nodes == (3**7, 3**9) and d[1].inputs[6] == "cos_psi"
    assert p.nodes == d.nodes and p[1].inputs[6] == "q3"  # the printed raw azimuth
    assert s[0] == d[0] and s[1].m == 10 and {"cos_psi", "sin_psi"} <= set(s[1].inputs) and s.nodes[1] == 59049
    assert NetworkSpec.from_dict(d.to_dict()) == d and hash(d) == hash(NetworkSpec.from_dict(d.to_dict()))


def test_centres_as_one_number_or_a_list_and_the_lattice_follows():
    cfg = config.load_config("default", {"network.centres1": [2, 3, 4, 5, 3, 3, 3]})
    assert cfg.networks[0].nodes == 2 * 3 * 4 * 5 * 27 and cfg.network.centres2 == (3,) * 9
    lat = cfg.lattices[0]
    lo, hi = zip(*cfg.network.ranges1)
    # the last centre sits on hi: lo + (c - 1) spacing
    assert list(lat[:, 0] + (cfg.networks[0].centres - __import__("numpy").ones(7)) * lat[:, 1]) == pytest.approx(hi)
    assert cfg.tolerances.size == cfg.networks.n_state
    assert config.load_config("default", {"network.centres1": 3}).hash == config.load_config().hash


BAD = [
    ({"network.inputs1": ["q1", "bogus"]}, "network.inputs1: unknown signal 'bogus' (known: q1,"),
    ({"network.inputs2": ["q2", "q2"], "network.ranges2": [[0, 1]] * 2}, "network.inputs2: signal 'q2' listed twice"),
    ({"network.centres1": 1}, "network.centres1: a lattice needs at least 2 centres"),
    ({"network.centres2": [3, 3]}, "network.centres2: 2 centre counts for 9 inputs"),
    ({"network.ranges1": [[0, 1]]}, "network.ranges1: must be a list of 7 [lo, hi] pairs"),
    ({"network.inputs1": ["q1", "tau1"], "network.ranges1": [[0, 1]] * 2}, "network 1 cannot take 'tau1'"),
    ({"network.centres2": 7}, "= 40,355,794 weights, which need about 5,166 MB"),
    ({"network.q3_input": "raw"}, "network.q3_input: replaced by network.inputs2"),
    ({"network.inputs1": "q1"}, "network.inputs1: must be a non-empty list of signal names"),
]


@pytest.mark.parametrize("over,msg", BAD, ids=[m[:30] for _, m in BAD])
def test_bad_network_specifications_name_the_field(over, msg):
    with pytest.raises(ConfigError) as exc:
        config.load_config("default", over)
    assert msg in str(exc.value) and "\n" not in str(exc.value)


def test_the_memory_guard_is_a_field():
    cfg = config.load_config("default", {"network.centres2": 7, "network.max_weight_mb": 6000,
                                         "simulation.max_log_mb_per_s": 500})
    assert cfg.networks.nodes[1] == 7**9


def test_unknown_signal_from_the_command_line_is_one_line_exit_2():
    out = subprocess.run([sys.executable, "-m", "heli_sym.cli", "config", "show", "--set",
                          'network.inputs1=["q1", "dq9"]'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "network.inputs1: unknown signal 'dq9'" in lines[0], out.stderr


def test_every_signal_has_meaning_unit_and_label():
    assert all(len(v) == 3 and all(v) for v in SIGNALS.values())
    assert {"cos_psi", "sin_psi", "tau1", "ddq3"} <= set(SIGNALS)


def test_stored_configuration_with_q3_input_is_upgraded():
    raw = config.load_config().to_dict()
    for mode, want in (("raw", "q3"), ("phase", "cos_psi")):
        old = {**raw, "network": {k: v for k, v in raw["network"].items() if k not in ("inputs2",)} | {"q3_input": mode}}
        cfg = config.Config.from_dict(config.upgrade_stored(old))
        assert cfg.network.inputs2[6] == want


def test_the_symbolic_closed_loop_forms_every_signal_and_only_those():
    """SIGNALS (what a configuration may name) is what ClosedLoop.signals forms."""
    import casadi as ca

    from heli_sym.control.closed_loop import closed_loop
    from heli_sym.control.vectors import REF

    cl = closed_loop(config.load_config().networks)
    r = dict(zip(REF, ca.vertsplit(cl.sym.r)))
    assert set(cl.signals(r, tau1=ca.SX.sym("tau1"))) == set(SIGNALS)
    assert set(cl.signals(r)) == set(SIGNALS) - {"tau1"}
