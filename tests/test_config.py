"""Configs: built-in names, YAML files, one-line errors naming the file and the key."""

import pytest
import yaml

from selfvoxelo.config import BUILTIN_CONFIGS, Config, load_config
from selfvoxelo.errors import ConfigError


def test_paper_config_spells_out_the_code_defaults():
    paper = load_config("paper")
    assert paper == Config(name="paper")
    assert paper.preprocess.grid_shape == (40, 768, 1408)
    assert paper.model.encoder_channels == (16, 32, 64, 64)


def test_small_config_is_lighter():
    small, paper = load_config("small"), load_config("paper")
    assert small.name == "small"
    assert small.preprocess.grid_shape == (20, 384, 704)
    assert small.preprocess.max_voxels < paper.preprocess.max_voxels
    assert all(s < p for s, p in zip(small.model.encoder_channels, paper.model.encoder_channels))


def test_yaml_file_round_trip(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text(load_config("small").to_yaml().replace("name: small", "name: mine"))
    loaded = load_config(path)
    assert loaded.name == "mine" and loaded.model == load_config("small").model


def test_a_file_without_name_is_named_after_it(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump({"model": {"fc_channels": 64}}))
    config = load_config(path)
    assert config.name == "tiny" and config.model.fc_channels == 64


@pytest.mark.parametrize(
    "content, key",
    [
        ({"model": {"encoder_chanels": [8, 16, 32, 32]}}, "model.encoder_chanels: unknown key"),
        ({"preprocess": {"max_voxels": "many"}}, "preprocess.max_voxels"),
        ({"training": {}}, "training: unknown key"),
        ({"preprocess": {"voxel_size": [0.3, 0.1, 0.2]}}, "extent along x"),
        ({"model": {"flow_stages": [5]}}, "flow_stages"),
        ({"model": {"bev_correlation": -1}}, "bev_correlation"),
        ({"model": {"pool_cells": [0, 4]}}, "pool_cells"),
        ({"loss": {"motion": "flow_fit"}}, "model.motion_readout must be flow_fit"),
        (
            {
                "loss": {
                    "spherical": False,
                    "range_alignment": False,
                    "transformation_residual": False,
                    "flow_supervision": False,
                }
            },
            "every loss term is off",
        ),
        ({"model": {"flow_stages": [0, 1, 2]}}, "loss.flow_head_weights has 2 weight(s) for 3 flow heads"),
        (
            {"model": {"mirror_average": True}, "preprocess": {"extent_min": [-70.4, -30.4, -3.0]}},
            "y extent (-30.4..38.4 m) is not symmetric",
        ),
    ],
)
def test_bad_keys_give_one_line_naming_file_and_key(tmp_path, content, key):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(content))
    with pytest.raises(ConfigError) as error:
        load_config(path)
    message = str(error.value)
    assert "\n" not in message and str(path) in message and key in message


def test_unknown_name_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="nonesuch: not a config file, nor a built-in config") as error:
        load_config("nonesuch")
    assert all(name in str(error.value) for name in BUILTIN_CONFIGS)
    path = tmp_path / "broken.yaml"
    path.write_text("model: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(path)
