"""Every field of glovedrv.settings.Settings is documented in its docstring (``name``: what it does)."""

from __future__ import annotations

from dataclasses import fields

import pytest

from glovedrv.errors import UsageError
from glovedrv.settings import Settings


@pytest.mark.parametrize("name", [f.name for f in fields(Settings)])
def test_every_setting_is_documented(name):
    assert f"``{name}``:" in (Settings.__doc__ or ""), f"setting {name!r} has no entry in Settings' docstring"


def test_unknown_keys_go_to_extra_and_bad_values_are_refused():
    s = Settings.from_mapping({"policy": "thesis", "noise_sigma": 2.0})
    assert s.policy == "thesis" and s.extra["noise_sigma"] == 2.0
    assert Settings().policy is None  # the hand profile's policy, else best (glovedrv.pipeline.policy_name)
    with pytest.raises(UsageError, match="setting 'loop' must be true or false"):
        Settings(loop="yes")  # type: ignore[arg-type]
