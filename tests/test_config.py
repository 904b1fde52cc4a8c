"""Dotted overrides: values parsed as YAML, except for string fields, which take the text."""

from dataclasses import dataclass, field

import pytest

from online_gpis.config import ConfigError, apply_overrides


@dataclass(frozen=True)
class Inner:
    rate: float = 0.1
    name: str = "a"


@dataclass(frozen=True)
class Outer:
    inner: Inner = field(default_factory=Inner)
    label: str | None = None
    flag: bool = False
    steps: int = 3


def test_string_fields_take_the_text_as_written():
    cfg = apply_overrides(Outer(), ["inner.name=true", "label=1e-3", "flag=true", "inner.rate=1e-3"])
    assert cfg.inner.name == "true" and cfg.label == "1e-3"
    assert cfg.flag is True and cfg.inner.rate == pytest.approx(1e-3)


def test_bad_values_and_paths_still_name_the_problem():
    with pytest.raises(ConfigError, match="steps"):
        apply_overrides(Outer(), ["steps=abc"])
    with pytest.raises(ConfigError, match="nope"):
        apply_overrides(Outer(), ["inner.nope=1"])


def test_run_config_estimator_true_is_a_name():
    from online_gpis.experiments.run import make_config

    assert make_config("point", "gpis", 0, ["estimator=true"]).estimator == "true"


def test_neutral_fields_are_declared_on_the_configs():
    """Which settings change a result is declared on the fields (``NEUTRAL``), nested sections
    included; the table reads it from there."""
    from online_gpis.config import is_neutral, neutral_keys
    from online_gpis.experiments.run import RunConfig

    keys = neutral_keys(RunConfig)
    assert keys == {"device", "figure", "threads", "video", "record", "recording", "surface",
                    "gpis.chunk_threads", "gpis.fused_kernels"}
    assert is_neutral("surface.resolution_m", keys) and is_neutral("recording", keys)
    assert not is_neutral("gpis.zeta", keys) and not is_neutral("recordings", keys)
    assert not is_neutral("mppi.samples", keys) and not is_neutral("env.link_mass_scale", keys)
