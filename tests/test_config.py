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
        ({"model": {"refine_passes": 2}}, "model.refine_passes: unknown key (now inference.refine_passes)"),
        ({"model": {"bev_correlation": 2}}, "model.bev_correlation: unknown key (removed"),
        ({"inference": {"refine_passes": 0}}, "inference.refine_passes"),
        ({"loss": {"motion": "flow_fit"}}, "inference.motion_readout must be flow_fit"),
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
            {"inference": {"mirror_average": True}, "preprocess": {"extent_min": [-70.4, -30.4, -3.0]}},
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


def test_an_older_config_migrates_its_inference_keys_and_refuses_a_removed_option():
    """A checkpoint written before the inference section existed loads: its inference keys move, a
    removed key at the value where it did nothing goes; another value is one line naming it."""
    from selfvoxelo.config import config_from_dict, migrate

    old = load_config("small").to_dict()
    inference = old.pop("inference")
    old["model"].update({key: inference[key] for key in ("motion_readout", "refine_passes", "mirror_average")})
    old["model"].update(
        reverse_average=True,
        flow_fit_robust_m=0.4,
        encoder_dtype="float32",
        inference_weights="last",
        bev_correlation=0,
        pool_cells=[1, 1],
        head_negative_slope=0.0,
        own_yaw_bias_deg=0.02,
    )
    old["preprocess"]["inference_max_voxels"] = 24000
    old["train"].update(own_bias_pairs=120, relative_yaw_deg=0.0)
    migrated = config_from_dict(migrate(old, "old.pt"), "old.pt")
    assert migrated.model == load_config("small").model
    assert migrated.inference == load_config("small").inference.model_copy(update={"weights": "last"})
    old["model"]["bev_correlation"] = 2
    with pytest.raises(ConfigError) as error:
        migrate(old, "old.pt")
    assert "old.pt: model.bev_correlation is 2, an option this selfvoxelo no longer has" in str(error.value)
    old["model"].update(bev_correlation=0, mirror_average=False, reverse_average=False)
    with pytest.raises(ConfigError, match="model.own_yaw_bias_deg is 0.02"):
        migrate(old, "old.pt")  # without a mirrored or backwards reading, that yaw was taken off


def test_the_shipped_recipe_reads_as_the_shipped_model():
    """The built-in recipe of the shipped model trains `small` at odometry's voxel cap and says how
    odometry reads it: a model it makes needs no `checkpoint set`."""
    from selfvoxelo.model.checkpoint import load_checkpoint, stored_config
    from selfvoxelo.zoo import shipped_model

    recipe = load_config("small_sim_highways")
    shipped = stored_config(load_checkpoint(shipped_model()), "shipped")
    assert recipe.inference == shipped.inference and recipe.inference.refine_passes == 3
    assert recipe.model == shipped.model and recipe.preprocess == shipped.preprocess
    assert recipe.loss == shipped.loss and recipe.train == shipped.train
