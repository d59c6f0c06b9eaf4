"""docs/configuration.md is generated from ins_gnss/config.py and cannot drift from it: the test
regenerates it and fails when the committed file differs (run `python
scripts/make_config_docs.py` after changing config.py). Also: the generator refuses a schema key
the docstring does not document, and a documented default that differs from the schema's."""
import pytest

from ins_gnss import config, config_docs


def test_the_committed_configuration_page_is_the_generated_one():
    committed = config_docs.DOCS_PATH.read_text(encoding="utf-8")
    assert committed == config_docs.render(), (
        "docs/configuration.md differs from what ins_gnss/config.py gives: run "
        "python scripts/make_config_docs.py and commit the page")


def test_every_key_of_the_schema_is_on_the_page():
    text = config_docs.render()
    for section, keys in config._SCHEMA.items():
        assert f"## [{section}]" in text
        for key in keys:
            assert f"`{key}`" in text, (section, key)


def test_an_undocumented_key_is_refused():
    schema = {s: dict(k) for s, k in config._SCHEMA.items()}
    schema["imu"]["made_up_key"] = 1.0
    with pytest.raises(config_docs.ConfigDocsError, match="made_up_key"):
        config_docs.render(schema)


def test_a_documented_default_that_differs_from_the_schema_is_refused():
    schema = {s: dict(k) for s, k in config._SCHEMA.items()}
    schema["imu"]["gyro_arw"] = 0.5                    # the docstring says 0.3
    with pytest.raises(config_docs.ConfigDocsError, match="gyro_arw"):
        config_docs.render(schema)


def test_the_accepted_values_are_what_load_config_accepts():
    """The rules on the page come from asking parse_config: spot checks against its own
    refusals."""
    assert config_docs.rule("gnss", "correlated_fraction", 0.8) == ">= 0 and <= 1"
    assert config_docs.rule("imu", "bias_corr_time", 1000.0) == "> 0"
    assert config_docs.rule("imu", "gyro_arw", 0.3) == ">= 0 and <= 600"
    assert config_docs.rule("gnss", "gate_max_rejections", 5) == "a whole number >= 0"
    assert config_docs.rule("gnss", "use_velocity", True) == "true or false"


def test_the_check_mode_says_when_the_page_is_stale(tmp_path, capsys):
    stale = tmp_path / "configuration.md"
    stale.write_text("old\n", encoding="utf-8")
    assert config_docs.main(["--check", str(stale)]) == 1
    assert config_docs.main([str(stale)]) == 0
    assert config_docs.main(["--check", str(stale)]) == 0
