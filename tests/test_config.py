"""Configuration: defaults, the bundled file, refusals with one-line messages, frozen models."""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path
from typing import Any

import pytest
from pydantic import ValidationError

from seabotd.config import (
    CONFIG_VERSION,
    MAX_FILE_BYTES,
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
    path = write(tmp_path, "[float]\nbattery_capacity_wh = -226.0\n")
    message = refusal(path)
    assert str(path) in message
    assert "float.battery_capacity_wh" in message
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


# -- strict types ------------------------------------------------------------------------

FAULT = '{ device = "piston", kind = "nack", start_s = 5.0 }'


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[float]\nmass_kg = true\n", "float.mass_kg"),  # not 1 kg
        ('[float]\nmass_kg = "9"\n', "float.mass_kg"),  # not 9 kg
        ("[float]\npiston_stroke_ticks = 2400.0\n", "float.piston_stroke_ticks"),
        ("[sim]\nseed = 1.5\n", "sim.seed"),
        ("[sim]\nseed = true\n", "sim.seed"),
        ("[recorder]\nenabled = 1\n", "recorder.enabled"),
        ("float_id = 7\n", "float_id"),
        ("[sim]\nstart_utc = 2019-10-10T15:05:00Z\n", "sim.start_utc"),  # a string is asked
        ("[hull]\ntube = 3\n", "hull.tube"),
        (f"[sim]\nfaults = {FAULT}\n", "sim.faults"),  # a table, not an array
        ('[sim]\nfaults = [{ device = "piston", kind = "nack", start_s = "5" }]\n', "start_s"),
    ],
)
def test_a_wrong_type_is_refused_not_converted(tmp_path: Path, text: str, key: str) -> None:
    message = refusal(write(tmp_path, text))
    assert key in message


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[float]\nmass_kg = inf\n", "float.mass_kg"),
        ("[float]\nchi_m2 = nan\n", "float.chi_m2"),
        ("[float]\npiston_volume_max_m3 = inf\n", "float.piston_volume_max_m3"),
        ("[sim]\nchi2_m = -inf\n", "sim.chi2_m"),
        ("[hull]\ncap_radius_m = nan\n", "hull.cap_radius_m"),
        (
            '[sim]\nfaults = [{ device = "piston", kind = "jam", start_s = 1.0, '
            "duration_s = inf }]\n",
            "sim.faults.0.duration_s",
        ),
    ],
)
def test_infinities_and_nan_are_refused(tmp_path: Path, text: str, key: str) -> None:
    message = refusal(write(tmp_path, text))
    assert key in message
    assert "finite" in message


def test_integers_arrays_and_tables_are_still_accepted(tmp_path: Path) -> None:
    text = (
        "[float]\nmass_kg = 10\nchi_m2 = 0\n"
        "[hull.tube]\nyoung_modulus_pa = 2300000000\n"
        f"[sim]\nfaults = [{FAULT}]\n"
    )
    cfg = load_config(write(tmp_path, text))
    assert cfg.float.mass_kg == 10.0 and isinstance(cfg.float.mass_kg, float)
    assert cfg.float.chi_m2 == 0.0 and isinstance(cfg.float.chi_m2, float)
    assert cfg.hull.tube.young_modulus_pa == 2.3e9
    assert isinstance(cfg.sim.faults, tuple) and cfg.sim.faults[0].duration_s is None


# -- absurd values -----------------------------------------------------------------------


def test_every_default_is_within_its_bounds() -> None:
    assert Config.model_validate(Config().model_dump()) == Config()


@pytest.mark.parametrize(
    ("text", "key"),
    [
        ("[sim]\nphysics_step_s = 10\n", "sim.physics_step_s"),
        ("[recorder]\nflush_period_s = 1e-9\n", "recorder.flush_period_s"),
        ("[recorder]\nqueue_size = 1000000000000\n", "recorder.queue_size"),
        ("[pressure_sensor]\nperiod_s = 1e-9\n", "pressure_sensor.period_s"),
        ("[pressure_sensor]\nperiod_s = 1e300\n", "pressure_sensor.period_s"),
        ("[piston]\nperiod_s = 1e-9\n", "piston.period_s"),
        ("[float]\ngravity_m_s2 = 1e300\n", "float.gravity_m_s2"),
        ("[float]\nwater_density_kg_m3 = 1e300\n", "float.water_density_kg_m3"),
        ("[float]\nmass_kg = 1e300\n", "float.mass_kg"),
        ("[float]\nmax_depth_m = 1e300\n", "float.max_depth_m"),
        ("[float]\ndrag_coefficient = 5e-324\n", "float.drag_coefficient"),
        ("[float]\nchi_m2 = 1e300\n", "float.chi_m2"),
        ("[hull.tube]\nyoung_modulus_pa = 1e-300\n", "hull.tube.young_modulus_pa"),
        ("[hull]\ntube_thickness_m = 1e-300\n", "hull.tube_thickness_m"),
        ("[control]\nlimit_velocity_m_s = 1e300\n", "control.limit_velocity_m_s"),
        ("[control]\npole_s = -1e300\n", "control.pole_s"),
        ("[design]\nvelocity_disturbance_m_s = 1e300\n", "design.velocity_disturbance_m_s"),
        ("[sim]\natmospheric_pressure_pa = 1e300\n", "sim.atmospheric_pressure_pa"),
        ("[sim]\nwater_temperature_c = -1e300\n", "sim.water_temperature_c"),
        ("[mission]\nmax_depth_m = 1e6\n", "mission.max_depth_m"),
    ],
)
def test_absurd_values_are_refused(tmp_path: Path, text: str, key: str) -> None:
    message = refusal(write(tmp_path, text))
    assert key in message
    assert "should be" in message  # pydantic's "Input should be less than ..." and so on


def test_sane_extremes_are_accepted(tmp_path: Path) -> None:
    text = (
        "[sim]\nphysics_step_s = 0.1\n[recorder]\nflush_period_s = 0.05\n"
        "[float]\nmax_depth_m = 11000\n"
    )
    cfg = load_config(write(tmp_path, text))
    assert cfg.sim.physics_step_s == 0.1
    assert cfg.recorder.flush_period_s == 0.05


def test_float_id_is_capped_at_64_characters(tmp_path: Path) -> None:
    assert load_config(write(tmp_path, f'float_id = "{"f" * 64}"\n')).float_id == "f" * 64
    message = refusal(write(tmp_path, f'float_id = "{"f" * 65}"\n'))
    assert "float_id" in message
    assert "at most 64 characters" in message


# -- huge and endless files ----------------------------------------------------------------


def test_a_file_of_exactly_the_cap_is_read(tmp_path: Path) -> None:
    path = tmp_path / "big.toml"
    line = "# " + "x" * 1021 + "\n"  # 1 KiB
    path.write_text(line * (MAX_FILE_BYTES // len(line)))
    assert path.stat().st_size == MAX_FILE_BYTES
    assert load_config(path) == Config()


def test_a_file_over_the_cap_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "huge.toml"
    path.write_text("#" * MAX_FILE_BYTES + "\n")
    message = refusal(path)
    assert message == f"{path}: larger than 1024 KiB: not a TOML file to read"


def test_an_endless_file_is_refused_after_the_cap() -> None:
    message = refusal(Path("/dev/zero"))
    assert message.startswith("/dev/zero: larger than 1024 KiB")


def test_a_fifo_is_read(tmp_path: Path) -> None:
    fifo = tmp_path / "config.fifo"
    os.mkfifo(fifo)

    def feed() -> None:
        with open(fifo, "w") as f:
            f.write("[float]\nmass_kg = 10.0\n")

    writer = threading.Thread(target=feed)
    writer.start()
    try:
        assert load_config(fifo).float.mass_kg == 10.0
    finally:
        writer.join(timeout=10)


def test_a_directory_is_refused_on_one_line(tmp_path: Path) -> None:
    assert refusal(tmp_path) == f"{tmp_path}: a directory, not a TOML file to read"


# -- partial hull materials ----------------------------------------------------------------


def test_a_partial_tube_keeps_the_other_pc_keys(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[hull.tube]\npoisson_ratio = 0.3\n"))
    default = Config().hull
    assert cfg.hull.tube.poisson_ratio == 0.3
    assert cfg.hull.tube.young_modulus_pa == default.tube.young_modulus_pa == 2.3e9
    assert cfg.hull.tube.elastic_limit_pa == default.tube.elastic_limit_pa
    assert cfg.hull.tube.density_kg_m3 == default.tube.density_kg_m3
    assert cfg.hull.caps == default.caps


def test_a_partial_caps_keeps_the_other_pom_keys(tmp_path: Path) -> None:
    cfg = load_config(write(tmp_path, "[hull.caps]\ndensity_kg_m3 = 1500\n"))
    default = Config().hull
    assert cfg.hull.caps.density_kg_m3 == 1500.0
    assert cfg.hull.caps.young_modulus_pa == default.caps.young_modulus_pa == 2.8e9
    assert cfg.hull.caps.poisson_ratio == default.caps.poisson_ratio
    assert cfg.hull.tube == default.tube


def test_a_partial_material_is_still_validated(tmp_path: Path) -> None:
    message = refusal(write(tmp_path, "[hull.caps]\npoisson_ratio = 0.7\ncolour = 'red'\n"))
    assert "hull.caps.poisson_ratio" in message
    assert "hull.caps.colour: unknown key" in message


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


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("estimation", "v0_prior_m3", 1.0),
        ("estimation", "v0_prior_m3", -1e-3),
        ("estimation", "chi_prior_m2", -1e-6),
        ("estimation", "chi_prior_m2", 1.0),
    ],
)
def test_absurd_priors_are_refused(tmp_path: Path, section: str, key: str, value: float) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[{section}]\n{key} = {value!r}\n")
    with pytest.raises(ConfigError, match=key):
        load_config(path)


def test_two_devices_cannot_share_an_i2c_address(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text("[internal_sensor]\naddress = 0x77\n")  # the 89BSD's
    with pytest.raises(ConfigError, match="pressure_sensor's too"):
        load_config(path)


def test_default_toml_spells_out_every_key() -> None:
    """config/default.toml is the reference: every key of every section is written out
    (but those unset by default, which it shows commented out)."""
    import tomllib

    data = tomllib.loads(DEFAULT_TOML.read_text())
    missing = []
    for name in Config.model_fields:
        section = getattr(Config(), name)
        if not hasattr(type(section), "model_fields"):
            continue
        written = data.get(name, {})
        for key in type(section).model_fields:
            sub = getattr(section, key)
            if hasattr(type(sub), "model_fields"):  # hull.tube, hull.caps
                continue
            unset = {
                ("sim", "start_utc"),
                ("sim", "seafloor_depth_m"),
                ("sim", "faults"),
                ("hull", "cap_radius_m"),
                ("commands", "key_file"),
                ("commands", "counter_file"),
                ("iridium", "key_file"),
                ("iridium", "counter_file"),
                ("mission", "spool_dir"),
            }
            if key not in written and (name, key) not in unset:
                missing.append(f"{name}.{key}")
    assert missing == []


def test_a_config_nested_too_deeply_is_one_line(tmp_path: Path) -> None:
    path = write(tmp_path, "a = " + "[" * 5000 + "]" * 5000 + "\n")
    assert refusal(path) == f"{path}: malformed TOML: nested too deeply to read"


def test_a_config_with_an_integer_too_long_to_convert_is_one_line(tmp_path: Path) -> None:
    """tomllib raises a plain ValueError (not a TOMLDecodeError) for an integer of more
    than 4300 digits: it was a traceback."""
    path = write(tmp_path, "[float]\nmass_kg = 1" + "0" * 4300 + "\n")
    assert refusal(path).startswith(f"{path}: malformed TOML: Exceeds the limit (4300 digits)")


def test_the_float_configuration_loads_and_enables_the_links() -> None:
    cfg = load_config(REPO / "config" / "float.toml")
    assert cfg.zenoh.enabled and cfg.zenoh.listen == ("tcp/0.0.0.0:7447",)
    assert cfg.commands.key_file == "/etc/seabotd/command.key"
    assert cfg.iridium.key_file == "/etc/seabotd/iridium.key"
    assert cfg.commands.counter_file != cfg.iridium.counter_file


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("estimation", "v0_sigma_m3", "1e308"),
        ("estimation", "gate_sigmas", "1e308"),
        ("estimation", "depth_noise_m", "1.0"),
        ("estimation", "acceleration_noise_m_s2", "1e308"),
        ("estimation", "v0_drift_m3_per_sqrt_s", "1e308"),
        ("estimation", "chi_sigma_m2", "1e308"),
        ("control", "deadband_ticks", "1e308"),
        ("control", "transition_depth_m", "1e308"),
    ],
)
def test_estimation_and_control_values_beyond_reason_are_refused(
    tmp_path: Path, section: str, key: str, value: str
) -> None:
    """They overflowed the EKF (a traceback) or made a stop silently a surface stop."""
    message = refusal(write(tmp_path, f"[{section}]\n{key} = {value}\n"))
    assert f"{section}.{key}: Input should be less than or equal to" in message


def test_a_file_with_a_byte_order_mark_is_read(tmp_path: Path) -> None:
    """Some Windows editors begin UTF-8 with a BOM; tomllib refused it at line 1, column 1."""
    path = tmp_path / "c.toml"
    path.write_bytes(b"\xef\xbb\xbf[power]\nwatchdog_min = 30\n")
    assert load_config(path).power.watchdog_min == 30


@pytest.mark.parametrize(
    ("data", "said"),
    [
        (
            {"estimation": {"regain_s": 600}},
            "estimation.regain_s = 600 s is not below safety.max_estimate_outage_s = 30 s",
        ),
        (
            {"estimation": {"regain_s": 10}, "safety": {"max_estimate_outage_s": 10}},
            "estimation.regain_s = 10 s is not below safety.max_estimate_outage_s = 10 s",
        ),
        (
            {"pressure_sensor": {"period_s": 10}},
            "pressure_sensor.period_s = 10 s is not below safety.max_control_silence_s = 5 s",
        ),
    ],
)
def test_a_wait_that_a_safety_rule_cuts_short_is_refused(data: dict[str, Any], said: str) -> None:
    """Accepted, each of these made every blind spell (or every mission) end in an ascent."""
    with pytest.raises(ValidationError, match=re.escape(said)):
        Config.model_validate(data)
    Config.model_validate({"estimation": {"regain_s": 29}, "pressure_sensor": {"period_s": 4}})


@pytest.mark.parametrize(
    ("data", "said"),
    [
        ({"control": {"hold_buoyancy_m3": 0}}, "control.hold_buoyancy_m3 = 0 m3 is below two"),
        (
            {"control": {"hold_buoyancy_m3": 1.4319e-7}},
            "control.hold_buoyancy_m3 = 1.4319e-07 m3 is below two piston ticks "
            "(float.piston_tick_volume_m3 = 7.16e-08 m3, so 1.432e-07 m3)",
        ),
        (
            {"control": {"hold_buoyancy_m3": 7.16e-7}, "float": {"piston_tick_volume_m3": 4e-7}},
            "control.hold_buoyancy_m3 = 7.16e-07 m3 is below two piston ticks "
            "(float.piston_tick_volume_m3 = 4e-07 m3, so 8e-07 m3)",
        ),
    ],
)
def test_a_blind_margin_the_piston_cannot_resolve_is_refused(
    data: dict[str, Any], said: str
) -> None:
    """At 0 (with no creep either) a float with half its pressure readings lost went
    1.4 m past its stop: blind, it was no lighter than neutral."""
    with pytest.raises(ValidationError, match=re.escape(said)):
        Config.model_validate(data)
    Config.model_validate({"control": {"hold_buoyancy_m3": 1.432e-7, "hold_creep_m3_s": 0}})
