"""The `hap:` section of the env specs: HAP's decomposition parameters, validated by pydantic."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hap_gym.config.spec import SpecError, available_envs, load_env_spec
from hap_gym.hap.offline import decomposition_key, load_hap_params
from hap_gym.scene.taskspace import grid_poses
from hap_gym.util.paths import assets_dir, envs_dir


def _write_spec(tmp_path: Path, mutate) -> Path:
    raw = yaml.safe_load((envs_dir() / "bookshelf-ur5.yaml").read_text())
    raw["robot"]["urdf"] = str(assets_dir() / "ur5" / "ur5.urdf")
    mutate(raw)
    out = tmp_path / "spec.yaml"
    out.write_text(yaml.safe_dump(raw))
    return out


def test_every_env_states_its_parameters():
    for name in available_envs():
        spec = load_env_spec(name)
        assert load_hap_params(spec) is spec.hap  # the core takes the env's own model
    assert load_hap_params(load_env_spec("bookshelf-sawyer")).epsilon == 0.85
    assert load_hap_params(load_env_spec("bookshelf-ur5")).epsilon == 0.35


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (lambda r: r["hap"].__setitem__("epsilon", -0.1), "hap.epsilon"),
        (lambda r: r["hap"].__setitem__("epsilonn", 0.3), "hap.epsilonn"),
        (lambda r: r["hap"].__setitem__("num_roots", 2.5), "hap.num_roots"),
        (lambda r: r["hap"].__setitem__("metric_c", "l1"), "hap.metric_c"),
        (lambda r: r["hap"].__setitem__("coverage_target", 1.5), "hap.coverage_target"),
        (lambda r: r["hap"].pop("seed"), "hap.seed"),
        (lambda r: r.pop("hap"), "hap"),
    ],
)
def test_bad_hap_section_names_file_and_field(tmp_path, mutate, expected):
    path = _write_spec(tmp_path, mutate)
    with pytest.raises(SpecError) as e:
        load_env_spec(path)
    assert str(path) in str(e.value) and expected in str(e.value)


def test_overrides_are_validated_by_the_same_model():
    spec = load_env_spec("bookshelf-ur5")
    p = load_hap_params(spec, {"epsilon": 0.4, "zeta": None, "rho": 1})
    assert (p.epsilon, p.zeta, p.rho) == (0.4, None, 1.0)
    for bad, field in (
        ({"epsilonn": 0.3}, "hap.epsilonn"),
        ({"epsilon": 0}, "hap.epsilon"),
        ({"num_roots": 2.5}, "hap.num_roots"),
        ({"epsilon": "0.3"}, "hap.epsilon"),
    ):
        with pytest.raises(ValueError) as e:
            load_hap_params(spec, bad)
        assert field in str(e.value) and spec.source in str(e.value)


def test_cache_key_hashes_the_parameter_values_not_their_place():
    """The same parameters give the same key whether they come from the spec's section or are
    passed in with another section in the spec; other parameters give another key."""
    spec = load_env_spec("bookshelf-ur5")
    poses = grid_poses(spec)
    params = load_hap_params(spec)
    key = decomposition_key(spec, poses, params, False)
    other = spec.model_copy(update={"hap": spec.hap.model_copy(update={"epsilon": 0.5})})
    assert decomposition_key(other, poses, params, False) == key
    assert decomposition_key(other, poses, load_hap_params(other), False) != key
    assert decomposition_key(spec, poses, load_hap_params(spec, {"seed": 1}), False) != key
