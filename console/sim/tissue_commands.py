"""The tissue's palpation scene as commands set it (``PATCH /api/tissue``): validated whole first, then
applied, or refused naming the field (a 422 at the REST edge) with nothing changed.

References: ARCHITECTURE.md (single owner of state: commands are the only way in).
"""

from __future__ import annotations

import math

from console.plant import palpation as palp
from console.plant import tactile as tac
from console.sim.liveconfig import ConfigError, apply_patch
from console.sim.palpation_rig import PalpationRig

#: ``default``: the world's own tissue (no palpation); ``custom``: the patch with the given inclusions.
SCENE_NAMES = ("default", "custom", *palp.SCENES)
FIELDS = ("scene", "inclusions", "seed", "stiffness_n_per_m", "reveal", "tactile")
#: The tactile array's fields a patch may set (:class:`console.plant.tactile.TactileArray`).
TACTILE_FIELDS = ("rows", "cols", "size_m", "noise_kpa", "saturation_kpa", "rate_hz")
_INCLUSION_FIELDS = ("center_m", "radii_m", "stiffness_ratio")


def set_scene(w, patch) -> dict:
    """Apply a tissue patch (see :class:`console.sim.commands.SetTissueScene`); an empty one reads."""
    scene, rig, config, reveal = _checked(w, patch)
    from console.sim import world_commands

    if config is not None:
        k = config.tissue.stiffness_n_per_m
        world_commands.apply_config(w, {"tissue": {"stiffness_n_per_m": k}}, config)
    if scene == "default":
        world_commands.restore_default_tissue(w)
    elif rig is not None:
        rig.restart(w)
        w.palpation = rig
        w.surface = rig.surface
        w.tissue_revision += 1
        w.tissue_name = f"palpation {scene}"
    elif reveal is not None:
        w.palpation.revealed = reveal
    return public(w)


def _checked(w, patch):
    """``(scene, rig, config, reveal)`` of a patch checked whole (ConfigError naming the field)."""
    if not isinstance(patch, dict):
        raise ConfigError("tissue", f"must be an object, got {type(patch).__name__}")
    unknown = sorted(set(patch) - set(FIELDS))
    if unknown:
        raise ConfigError(unknown[0], f"unknown field; allowed: {', '.join(FIELDS)}")
    scene, inclusions = _scene(patch)
    seed, reveal = _seed_and_reveal(patch)
    for name in ("reveal", "tactile"):
        if name in patch and (scene == "default" or (scene is None and w.palpation is None)):
            raise ConfigError(name, "no palpation scene is set: set one first")
    old = w.palpation
    array = None if old is None else old.array  # a new scene keeps the array
    if "tactile" in patch:
        array = _array(patch["tactile"], array)
        if scene is None:  # a new array on the scene as it is: the scene afresh (its map anew) with it
            scene, inclusions, seed = old.scene, old.patch.inclusions, old.seed
            reveal = old.revealed if reveal is None else reveal
    rig = None
    if scene not in (None, "default"):
        if inclusions is None:
            inclusions = palp.scene_inclusions(scene, seed)
        revealed = (scene != "random") if reveal is None else reveal
        rig = PalpationRig(scene, inclusions, seed=seed, revealed=revealed, array=array)
    return scene, rig, _stiffness(w, patch), reveal


def _seed_and_reveal(patch: dict) -> tuple[int, bool | None]:
    seed, reveal = patch.get("seed", 0), patch.get("reveal")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise ConfigError("seed", "must be an integer in [0, 2**32)")
    if reveal is not None and not isinstance(reveal, bool):
        raise ConfigError("reveal", f"must be true or false, got {reveal!r}")
    return seed, reveal


def _stiffness(w, patch: dict):
    """The live config with the patch's layer stiffness, or None when it sets none."""
    if "stiffness_n_per_m" not in patch:
        return None
    try:
        return apply_patch(w.config, {"tissue": {"stiffness_n_per_m": patch["stiffness_n_per_m"]}})
    except ConfigError as exc:
        raise ConfigError("stiffness_n_per_m", exc.message) from None


def _scene(patch: dict):
    """The scene a patch names and its custom inclusions (None: the scene's own, or no new scene)."""
    scene, given = patch.get("scene"), patch.get("inclusions")
    if scene is not None and scene not in SCENE_NAMES:
        raise ConfigError("scene", f"unknown scene {scene!r}; the scenes: {', '.join(SCENE_NAMES)}")
    if given is not None:
        if scene not in (None, "custom"):
            raise ConfigError("inclusions", f"the {scene} scene has its own inclusions: use scene custom")
        return "custom", _inclusions(given)
    if scene == "custom":
        raise ConfigError("inclusions", "a custom scene needs its inclusions (an empty list: uniform)")
    return scene, None


def _array(given, old: tac.TactileArray | None) -> tac.TactileArray:
    """The tactile array a patch's ``tactile`` asks for, its other fields as ``old`` has them."""
    if not isinstance(given, dict):
        raise ConfigError("tactile", "must be an object")
    unknown = sorted(set(given) - set(TACTILE_FIELDS))
    if unknown:
        raise ConfigError(f"tactile.{unknown[0]}", f"unknown field; allowed: {', '.join(TACTILE_FIELDS)}")
    base = old or tac.TactileArray()
    f = base.face
    try:
        face = palp.Face(
            rows=given.get("rows", f.rows), cols=given.get("cols", f.cols),
            size_m=tuple(given.get("size_m", f.size_m)), subsamples=f.subsamples,
        )  # fmt: skip
        return tac.TactileArray(
            face=face, noise_kpa=float(given.get("noise_kpa", base.noise_kpa)),
            saturation_kpa=float(given.get("saturation_kpa", base.saturation_kpa)),
            rate_hz=float(given.get("rate_hz", base.rate_hz)),
        )  # fmt: skip
    except palp.PatchError as exc:
        field = exc.field if exc.field in TACTILE_FIELDS else "rows"
        raise ConfigError(f"tactile.{field}", exc.message) from None
    except (TypeError, ValueError) as exc:
        raise ConfigError("tactile", f"must hold numbers: {exc}") from None


def _inclusions(given) -> tuple[palp.Inclusion, ...]:
    if not isinstance(given, list | tuple) or len(given) > palp.MAX_INCLUSIONS:
        raise ConfigError("inclusions", f"must be a list of at most {palp.MAX_INCLUSIONS} inclusions")
    out = []
    for i, item in enumerate(given):
        where = f"inclusions.{i}"
        if not isinstance(item, dict) or set(item) != set(_INCLUSION_FIELDS):
            raise ConfigError(where, f"must be an object with {', '.join(_INCLUSION_FIELDS)}")
        c, r = _vector(f"{where}.center_m", item["center_m"]), _vector(f"{where}.radii_m", item["radii_m"])
        k = item["stiffness_ratio"]
        if isinstance(k, bool) or not isinstance(k, int | float) or not math.isfinite(k):
            raise ConfigError(f"{where}.stiffness_ratio", "must be a finite number")
        inc = palp.Inclusion(c, r, float(k))
        try:
            palp.check_inclusion(inc)
        except palp.PatchError as exc:
            raise ConfigError(f"{where}.{exc.field}", exc.message) from None
        out.append(inc)
    return tuple(out)


def _vector(field: str, v) -> tuple[float, float, float]:
    ok = isinstance(v, list | tuple) and len(v) == 3
    if not ok or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in v):
        raise ConfigError(field, "must be three finite numbers (m)")
    if not all(math.isfinite(x) for x in v):
        raise ConfigError(field, "must be three finite numbers (m)")
    return (float(v[0]), float(v[1]), float(v[2]))


def public(w) -> dict:
    """The tissue as ``GET /api/tissue`` shows it: the scene, its inclusions unless hidden, the layer's
    stiffness, the patch and the tactile array."""
    rig = w.palpation
    out = {"revision": w.tissue_revision, "stiffness_n_per_m": w.config.tissue.stiffness_n_per_m,
           "name": w.tissue_name}  # fmt: skip
    if rig is None:
        return {**out, "scene": "default" if w.tissue_name == "default" else "mesh", "inclusions": None,
                "reveal": True, "patch": None, "tactile": None}  # fmt: skip
    a = rig.array
    tactile = {"rows": a.face.rows, "cols": a.face.cols, "size_m": list(a.face.size_m),
               "noise_kpa": a.noise_kpa, "saturation_kpa": a.saturation_kpa,
               "rate_hz": a.rate_hz}  # fmt: skip
    scene = rig.tissue_json()
    return {**out, "scene": rig.scene, "inclusions": scene["inclusions"], "reveal": rig.revealed,
            "seed": rig.seed if rig.scene == "random" and rig.revealed else None, "patch": scene["patch"],
            "tactile": tactile}  # fmt: skip


def read_map(w) -> dict:
    if w.palpation is None:
        raise ValueError("no palpation scene is set: PATCH /api/tissue with a scene first")
    return w.palpation.map_json()
