"""The combiner policy is chosen by name in the hand profile (key ``policy``); ``--policy`` overrides it."""

from __future__ import annotations

import json

import pytest
import yaml

from glovedrv.cli.main import main
from glovedrv.errors import PluginError
from glovedrv.hookspecs import ComponentContext
from glovedrv.joints import FINGERS
from glovedrv.pipeline import build_pipeline, policy_name
from glovedrv.plugins import collect, get_plugin_manager
from glovedrv.settings import Settings
from glovedrv.temporal.combiner import BEST_POLICY, TABLES_POLICY, THESIS_POLICY

PLUGIN = '''
import numpy as np

from glovedrv.estimation.strategy import FingerAnswer
from glovedrv.hookspecs import hookimpl


class Everything:
    def combine(self, ctx, strategies):
        return {r: FingerAnswer(np.full(4, 1.0), "everything", 1.0) for r in range(5)}

    def reset(self):
        pass


@hookimpl
def glovedrv_register_policies(register):
    register("everything", lambda ctx: Everything())
'''


@pytest.fixture(scope="module")
def registry():
    return collect(get_plugin_manager(load_entrypoints=False))


def _with_policy(hand, policy):
    return hand.model_copy(update={"policy": policy})


@pytest.mark.parametrize(("policy", "want"), [(None, BEST_POLICY), ("thesis", THESIS_POLICY),
                                              ("tables", TABLES_POLICY)])
def test_the_profile_names_the_policy(registry, hand, camera, policy, want):
    ctx = ComponentContext(_with_policy(hand, policy), camera, Settings())
    pipe = build_pipeline(ctx, registry, find=False)
    assert policy_name(ctx) == (policy or "best") and pipe.combiner.policy == want
    assert (pipe.size is None) == (policy == "thesis")  # online size follows the profile's policy too


def test_the_setting_overrides_the_profile(registry, hand, camera):
    ctx = ComponentContext(_with_policy(hand, "thesis"), camera, Settings(policy="tables"))
    assert build_pipeline(ctx, registry, find=False).combiner.policy == TABLES_POLICY


def test_an_unknown_policy_in_the_profile_names_the_profile_key(registry, hand, camera):
    ctx = ComponentContext(_with_policy(hand, "nope"), camera, Settings())
    with pytest.raises(PluginError, match=r"hand profile 'default_right': key policy: unknown combiner policy "
                                          r"'nope' \(available: best, tables, thesis\)"):
        build_pipeline(ctx, registry, find=False)


def test_a_policy_name_in_a_profile_is_validated(hand):
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="policy"):
        type(hand).model_validate({**hand.model_dump(mode="python"), "policy": "two words"})


@pytest.fixture(scope="module")
def frames_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("frames")
    assert main(["render", "--motion", "open_to_fist", "--out", str(out), "--frames", "2", "--fps", "10"]) == 0
    return out


def test_estimate_runs_a_plugin_policy_the_profile_names(frames_dir, hand, tmp_path, capsys):
    plugins = tmp_path / "plugins"
    plugins.mkdir()
    (plugins / "everything_policy.py").write_text(PLUGIN)
    data = hand.model_dump(mode="json")
    data.update(name="policy_hand", policy="everything")
    prof = tmp_path / "policy_hand.yaml"
    prof.write_text(yaml.safe_dump(data))
    base = ["estimate", "--profile", str(prof), "--plugins-dir", str(plugins), str(frames_dir), "--json"]

    def sources(argv):
        capsys.readouterr()
        assert main(argv) == 0
        lines = capsys.readouterr().out.strip().splitlines()
        assert len(lines) == 2
        return {json.loads(ln)["fingers"][f]["source"] for ln in lines for f in FINGERS}

    assert sources(base) == {"everything"}
    assert "everything" not in sources([*base, "--policy", "best"])

    data["policy"] = "nope"
    prof.write_text(yaml.safe_dump(data))
    capsys.readouterr()
    assert main(base) == 2
    err = capsys.readouterr().err
    assert "hand profile 'policy_hand': key policy: unknown combiner policy 'nope'" in err and "everything" in err
