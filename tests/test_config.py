"""Configuration: defaults, the bundled file, refusals with one-line messages, frozen models."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from seabotd.config import (
    CONFIG_VERSION,
    Config,
    FloatConfig,
    SimConfig,
    load_config,
)
from seabotd.errors import ConfigError, SeabotError

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TOML = REPO / "config" / "default.toml"


def write(tmp_path: Path, text: str, name: str = "seabot.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def refusal(path: Path) -> str:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "\n" not in message
    return message


# -- defaults and the bundled file ---------------------------------------------------


def test_no_path_gives_the_reference_float() -> None:
    assert load_config(None) == Config()
    assert load_config() == Config()


def test_bundled_default_file_equals_the_model_defaults() -> None:
    assert DEFAULT_TOML.is_file()
    assert load_config(DEFAULT_TOML) == Config()


def test_empty_file_takes_every_default(tmp_path: Path) -> None:
    assert load_config(write(tmp_path, "")) == Config()


def test_a_partial_file_overrides_only_its_keys(tmp_path: Path) -> None:
    text = '[float]\nmass_kg = 10.0\n[sim]\nseed = 7\nstart_utc = "2019-10-10T15:05:00Z"\n'
    cfg = load_config(write(tmp_path, text))
    assert cfg.float.mass_kg == 10.0
    assert cfg.float.added_mass_kg == 9.0
    assert cfg.sim.seed == 7
    assert cfg.sim.start_utc == "2019-10-10T15:05:00Z"
    assert cfg.control == Config().control


def test_faults_are_read_as_a_tuple_of_models(tmp_path: Path) -> None:
    text = (
        "[sim]\nfaults = [\n"
        '  { device = "pressure", kind = "garbage", start_s = 32400.0, duration_s = 10.0 },\n'
        '  { device = "piston", kind = "nack", start_s = 5.0, duration_s = 1.0 },\n'
        "]\n"
    )
    faults = load_config(write(tmp_path, text)).sim.faults
    assert isinstance(faults, tuple)
    assert [(f.device, f.kind, f.start_s, f.duration_s) for f in faults] == [
        ("pressure", "garbage", 32400.0, 10.0),
        ("piston", "nack", 5.0, 1.0),
    ]


# -- refusals --------------------------------------------------------------------------


def test_unknown_top_level_key_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "version = 1\nbogus_key = 3\n")
    message = refusal(path)
    assert str(path) in message
    assert "bogus_key: unknown key" in message


def test_unknown_key_inside_a_section_names_the_dotted_path(tmp_path: Path) -> None:
    path = write(tmp_path, "[float]\nmass_kg = 9.0\nmas_kg = 9.0\n")
    message = refusal(path)
    assert message.startswith(f"{path}: ")
    assert "float.mas_kg: unknown key" in message


def test_unknown_key_in_a_nested_section(tmp_path: Path) -> None:
    path = write(tmp_path, "[hull.tube]\ncolour = 'red'\n")
    message = refusal(path)
    assert str(path) in message
    assert "hull.tube.colour: unknown key" in message


def test_unknown_section_is_refused(tmp_path: Path) -> None:
    message = refusal(write(tmp_path, "[estimator]\ngate_sigmas = 3.0\n"))
    assert "estimator: unknown key" in message


def test_malformed_toml_names_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, "[float\nmass_kg = = 9\n")
    message = refusal(path)
    assert str(path) in message
    assert "malformed TOML" in message


def test_non_utf8_file_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'float_id = "caf\xe9"\n')
    message = refusal(path)
    assert str(path) in message
    assert "UTF-8" in message


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    message = refusal(path)
    assert message == f"{path}: no such file"


def test_version_from_the_future_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, f"version = {CONFIG_VERSION + 1}\n")
    message = refusal(path)
    assert str(path) in message
    assert f"version {CONFIG_VERSION + 1}" in message
    assert "newer" in message


def test_version_zero_is_refused(tmp_path: Path) -> None:
    assert "version" in refusal(write(tmp_path, "version = 0\n"))


def test_negative_value_where_positive_required(tmp_path: Path) -> None:
    path = write(tmp_path, "[float]\ncross_section_m2 = -0.045\n")
    message = refusal(path)
    assert str(path) in message
    assert "float.cross_section_m2" in message
    assert "greater than 0" in message


def test_every_problem_is_reported_on_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, "[float]\nmass_kg = -1.0\n[piston]\nperiod_s = 0.0\nextra = 1\n")
    message = refusal(path)
    assert "float.mass_kg" in message
    assert "piston.period_s" in message
    assert "piston.extra: unknown key" in message
    assert message.count(f"{path}: ") == 3


@pytest.mark.parametrize("value", ["yesterday", "2019-10-10T15:06:00"])
def test_bad_sim_start_utc_is_refused_at_load(tmp_path: Path, value: str) -> None:
    """Validated once, at start: a start_utc that parse_utc refuses must not load.

    Otherwise the daemon's `sim_epoch` raises a bare ValueError (not a ConfigError)
    only when the simulation starts.
    """
    path = write(tmp_path, f'[sim]\nstart_utc = "{value}"\n')
    message = refusal(path)
    assert str(path) in message
    assert "sim.start_utc" in message


def test_wrong_type_is_refused(tmp_path: Path) -> None:
    message = refusal(write(tmp_path, '[control]\npole_s = "fast"\n'))
    assert "control.pole_s" in message


def test_inverted_piston_range_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, "[float]\npiston_volume_min_m3 = 1e-4\npiston_volume_max_m3 = 1e-5\n")
    assert "piston_volume_min_m3 must be below" in refusal(path)


def test_positive_pole_is_refused(tmp_path: Path) -> None:
    assert "control.pole_s" in refusal(write(tmp_path, "[control]\npole_s = 0.5\n"))


def test_config_error_is_a_seabot_error() -> None:
    assert issubclass(ConfigError, SeabotError)


# -- frozen models ---------------------------------------------------------------------


def test_models_are_frozen() -> None:
    cfg = Config()
    with pytest.raises(ValidationError):
        cfg.float_id = "other"  # type: ignore[misc]
    with pytest.raises(ValidationError):
        cfg.float.mass_kg = 1.0  # type: ignore[misc]
    with pytest.raises(ValidationError):
        cfg.sim.chi_m2 = 0.0  # type: ignore[misc]
    assert cfg.float.mass_kg == 9.0


def test_models_refuse_unknown_keyword_arguments() -> None:
    with pytest.raises(ValidationError):
        FloatConfig(mass=9.0)  # type: ignore[call-arg]


# -- the reference float -----------------------------------------------------------------


def test_reference_float_coefficients_of_eq_7() -> None:
    flt = Config().float
    assert flt.virtual_mass_kg == pytest.approx(18.0)
    # A = rho g / m_v = 1025 * 9.81 / 18
    assert flt.a == pytest.approx(558.625, rel=1e-9)
    assert flt.a == pytest.approx(558.6, abs=0.05)
    # B = C_d S rho / (2 m_v) = 1 * 0.045 * 1025 / 36
    assert flt.b == pytest.approx(1.28125, rel=1e-9)
    assert flt.b == pytest.approx(1.281, abs=5e-4)


def test_coefficients_follow_the_parameters() -> None:
    flt = FloatConfig(mass_kg=10.0, added_mass_kg=10.0, drag_coefficient=2.0)
    assert flt.a == pytest.approx(1025.0 * 9.81 / 20.0)
    assert flt.b == pytest.approx(2.0 * 0.045 * 1025.0 / 40.0)


def test_reference_piston_stroke_matches_table_1() -> None:
    flt = Config().float
    stroke = flt.piston_volume_max_m3 - flt.piston_volume_min_m3
    assert stroke == pytest.approx(1.7e-4, rel=0.02)
    assert flt.piston_tick_volume_m3 * flt.piston_stroke_ticks == pytest.approx(stroke, rel=0.01)


# -- the default simulation differs from what the estimator believes ----------------------


def test_default_simulation_has_a_quadratic_compressibility_term() -> None:
    assert Config().sim.chi2_m > 0


def test_default_v0_prior_is_far_from_the_true_offset() -> None:
    cfg = Config()
    stroke = cfg.float.piston_volume_max_m3 - cfg.float.piston_volume_min_m3
    assert abs(cfg.estimation.v0_prior_m3 - cfg.sim.piston_offset_m3) >= 0.2 * stroke


def test_default_chi_prior_is_far_from_the_true_chi() -> None:
    cfg = Config()
    assert cfg.sim.chi_m2 != 0
    assert abs(cfg.estimation.chi_prior_m2 - cfg.sim.chi_m2) >= 0.5 * abs(cfg.sim.chi_m2)


def test_sim_defaults_are_the_model_defaults() -> None:
    assert Config().sim == SimConfig()
    assert Config().sim.faults == ()
    assert Config().sim.start_utc is None
