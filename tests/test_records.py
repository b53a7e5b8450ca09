"""Parameter dataclasses survive a JSON round trip; foreign keys are errors."""

import json

import pytest

from cvip_sim.sim.params import PlatformParams
from cvip_sim.sim.records import from_plain, to_plain
from cvip_sim.sim.signal_chain import SignalChainConfig


def test_platform_params_round_trip_through_json():
    p = PlatformParams()
    text = json.dumps(to_plain(p))
    assert from_plain(PlatformParams, json.loads(text)) == p


def test_signal_chain_round_trip_keeps_switches():
    c = SignalChainConfig(noise=False, anti_alias_taps=31)
    assert from_plain(SignalChainConfig, json.loads(json.dumps(to_plain(c)))) == c


def test_unknown_and_misplaced_keys_are_named():
    d = to_plain(PlatformParams())
    d["stacks"]["stifness"] = 1.0
    with pytest.raises(ValueError, match=r"PlatformParams\.stacks: unknown keys \['stifness'\]"):
        from_plain(PlatformParams, d)
    with pytest.raises(ValueError, match="expected a mapping"):
        from_plain(PlatformParams, [1, 2])
    with pytest.raises(TypeError, match="cannot record"):
        to_plain(object())
