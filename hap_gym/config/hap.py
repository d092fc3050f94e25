"""HAP's offline-stage parameters: the `hap:` section of an env spec (envs/*.yaml).

The env computes its HAP decomposition, so its parameters belong to the env, next to the scene
they were tuned for. This model validates them (an unknown key, a wrong type or an out-of-range
value is an error naming the file and field); `hap_gym.hap.offline.load_hap_params` applies
`--set key=value` overrides through the same model, and the array core (`hap_gym.hap.decompose`)
takes the model as it is: these fields, with no defaults, are its only parameter list.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError


class HAPSpec(BaseModel):
    """Parameters of the ε-GHA decomposition (Sukkar et al., Alg. 1-4; paper Sec. VI)."""

    # strict: YAML and `--set` give numbers as numbers; a quoted "0.3" or `true` is an error
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    epsilon: float = Field(gt=0, allow_inf_nan=False, description="ε: |d_C − d_T| < ε per edge")
    edge_radius: float = Field(
        gt=0, allow_inf_nan=False, description="task-graph connection radius (m)"
    )
    num_roots: int = Field(ge=1, description="roots sampled from T_open per iteration")
    max_subspaces: int = Field(ge=1, description="stop after this many subspaces")
    min_subspace_size: int = Field(ge=1, description="a smaller new subspace ends the loop")
    coverage_target: float = Field(gt=0, le=1, description="stop at this share of valid nodes")
    c_max: float = Field(gt=0, allow_inf_nan=False, description="path cost of an unreached node")
    rho: float = Field(ge=0, allow_inf_nan=False, description="ρ: penalty per earlier mapping")
    rho_s: float = Field(ge=0, allow_inf_nan=False, description="ρ_s: bias towards q_avg⁰")
    zeta: float | None = Field(
        gt=0, allow_inf_nan=False, description="ζ: root threshold ‖q − q_avg⁰‖₂ (rad); null: off"
    )
    cspace_resolution: float = Field(
        gt=0, allow_inf_nan=False, description="segment collision-check step (rad)"
    )
    metric_c: Literal["linf", "l2"] = Field(description="configuration metric d_C")
    metric_t: Literal["l2", "linf"] = Field(description="task metric d_T on positions")
    seed: int = Field(ge=0, description="seed of the root sampling")


def hap_error_lines(err: ValidationError, prefix: str = "hap") -> list[str]:
    """One `prefix.field: message` line per error of a HAPSpec validation."""
    lines = []
    for e in err.errors():
        loc = ".".join([prefix, *(str(x) for x in e["loc"])])
        lines.append(f"  {loc}: {e['msg']}")
    return lines


def with_overrides(where: str, hap: HAPSpec, overrides: dict[str, Any]) -> HAPSpec:
    """`hap` with `overrides` applied and validated; a ValueError names `where` and the field."""
    if not overrides:
        return hap
    try:
        return HAPSpec.model_validate({**hap.model_dump(), **overrides})
    except ValidationError as err:
        fields = "; ".join(line.strip() for line in hap_error_lines(err))
        raise ValueError(f"{where}: invalid HAP parameter override {overrides}: {fields}") from None
