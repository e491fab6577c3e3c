"""Validated scene parameters. Reduced units: lengths in fibre diameters d, densities in d⁻².

One frozen dataclass per concern; each checks every field once, at construction, and says
which parameter is wrong and what range it must lie in.
"""

from __future__ import annotations

import json
import logging
import math
import re
import textwrap
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from . import layout
from .errors import FileFormatError, InputError
from .presets import PRESETS
from .fibres.parameters import WAD_KEYS, GenerationParameters, derived_defaults
from .model.calibration import ModelParameters, calibrate
from .protocol.onset import (ONSET_SPACING, ONSET_STALL_FRACTION, ONSET_START_FACTOR,
                             scan_densities)
from .protocol.parameters import ProtocolParameters
from .validation import Range, check_range, reject_unknown

# -- the whole scene -----------------------------------------------------------------------


#: Largest fibre volume fraction a compression may reach. Beyond ~0.5 fibres of round
#: cross-section are packed solid (the Toll regime and past it), contacts cover much of
#: the surface and Hertz contacts of bead pairs no longer describe them.
MAX_VOLUME_FRACTION = 0.5

#: Hold lengths that can be given in steps or in time (the time, when given, is used).
HOLD_KEYS = (("relax_steps", "relax_time"), ("compaction_relax_steps", "compaction_relax_time"))

log = logging.getLogger(__name__)

#: Scene keys that name a value differently from the parameter objects (the paper's names).
ALIASES = {"rho0_d2": "reference_density"}
#: A scene file's key naming the preset its other keys change.
EXTENDS_KEY = "extends"
#: ``--set key=none`` (``key = "none"`` in a file) clears a key: its default, or its
#: derived value, then applies. No key takes these words as a value.
NONE_WORDS = ("none", "None", "null")



#: The bond damping ratio a scene that sets none gets where its chains' zig-zag can grow:
#: b < d with a viscous hold (``relaxation``, ``ramp_relaxation`` or the protocol check's
#: second hold). The smoke wad at b = d/2, seed 3, grew it in the check's viscous hold
#: until the overlap-force guard stopped the run; ζ = 0.05 ran it to the end
#: (docs/limits.md). At b = d the smoke runs never grew it, and the fair preset, whose
#: viscous holds at dt = 0.4·b did, sets 0.05 itself (docs/relaxation.md (vi)).
DERIVED_BOND_DAMPING = 0.05


def derived_bond_damping(bead_spacing: float, representation: str, protocol) -> float:
    """The bond damping ratio of a scene whose ``bond_damping`` is not set."""
    viscous = (protocol.protocol_check or protocol.relaxation == "viscous"
               or protocol.ramp_relaxation == "viscous")
    return DERIVED_BOND_DAMPING if (representation == "bpm" and bead_spacing < 1.0
                                    and viscous) else 0.0


def _relaxed_needs_bpm(scene: "Scene") -> None:
    if scene.protocol.reference == "relaxed" and scene.model.representation != "bpm":
        raise InputError("reference = 'relaxed' needs representation = 'bpm': only bpm bonds "
                         "take their rest shape from the data file they are re-read from")


def _spin_drag_at_least_the_timestep(scene: "Scene") -> None:
    """LAMMPS applies a drag −I·ω/τ (``fix viscous/sphere``) as an explicit torque, so each
    step scales the spin by about 1 − dt/τ: for τ < dt/2 it reverses and grows, and only
    τ ≥ dt damps without reversing it. Measured: a spin drag of 0.1 τ at dt = 0.4 lost a
    bond within ten steps (docs/relaxation.md (vi)). It applies where the deck writes it:
    viscous relaxation in holds, ramps or the protocol check."""
    protocol = scene.protocol
    viscous = "viscous" in (protocol.relaxation, protocol.ramp_protocol.relaxation) or \
        protocol.protocol_check
    if not viscous:
        return
    timestep = calibrate(scene.generation.bead_spacing, scene.resolved_model()).timestep
    if protocol.rotation_damping_time < timestep:
        raise InputError("rotation_damping_time must be at least the timestep, "
                         f"{timestep:g} time units here (a shorter explicit drag reverses "
                         "the spin it damps and blows up), got "
                         f"{protocol.rotation_damping_time:g}")


#: Rules between keys of different groups, checked whenever a :class:`Scene` is made, so
#: that no Scene breaks one (each group's own ranges are checked by its dataclass).
CROSS_GROUP_RULES = (_relaxed_needs_bpm, _spin_drag_at_least_the_timestep)


def toml_value(value: Any) -> str:
    """A scene value as TOML writes it (and ``--set`` parses it): JSON strings are TOML
    basic strings, and Python's float repr (inf and nan included) is TOML's."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


def _fields(cls) -> list[str]:
    return [f.name for f in fields(cls)]


@dataclass(frozen=True)
class Scene:
    """Everything that defines a compression run: generation, fibre model, protocol.

    Scene files (TOML) and ``--set`` use one flat namespace of keys, the fields of
    :class:`GenerationParameters`, :class:`~wadsim.model.calibration.ModelParameters` and
    :class:`~wadsim.protocol.parameters.ProtocolParameters` (``rho0_d2`` is accepted for
    ``reference_density`` and ``rho_max_d2`` for ``compaction_ratio``·ρ0); tables named
    ``[generation]``, ``[model]``, ``[protocol]`` are accepted too.
    """

    generation: GenerationParameters = GenerationParameters()
    model: ModelParameters = ModelParameters()
    protocol: ProtocolParameters = ProtocolParameters()

    def __post_init__(self) -> None:
        for rule in CROSS_GROUP_RULES:
            rule(self)
        if not self.generation.resolved:      # checked once build has measured the onset
            return
        rho_max = self.protocol.compaction_ratio * self.generation.reference_density
        phi_max = rho_max * math.pi / 4
        if phi_max > MAX_VOLUME_FRACTION:
            limit = MAX_VOLUME_FRACTION * 4 / math.pi / self.generation.reference_density
            raise InputError(
                f"compaction_ratio {self.protocol.compaction_ratio:g} takes the wad to a "
                f"fibre volume fraction of {phi_max:.3g}; at reference_density "
                f"{self.generation.reference_density:g} it must be at most {limit:.4g} "
                f"(volume fraction {MAX_VOLUME_FRACTION:g})")

    @classmethod
    def from_mapping(cls, mapping: dict[str, Any], base: "Scene | None" = None) -> "Scene":
        flat: dict[str, Any] = {}
        given_as: dict[str, str] = {}       # canonical key -> how the mapping named it
        for key, value in mapping.items():
            items = value.items() if isinstance(value, dict) and \
                key in ("generation", "model", "protocol") else [(key, value)]
            where = f"[{key}] " if isinstance(value, dict) else ""
            for name, item in items:
                canonical = ALIASES.get(name, name)
                if canonical in given_as:
                    raise InputError(f"{given_as[canonical]} and {where}{name} both set "
                                     f"{canonical}: give it once")
                given_as[canonical] = f"{where}{name}"
                flat[canonical] = None if isinstance(item, str) and item in NONE_WORDS \
                    else item
        if "rho_max_d2" in flat and "compaction_ratio" in flat:
            raise InputError("compaction_ratio and rho_max_d2 both set the final density: "
                             "give one of them")
        base = base or cls()
        _reconcile_reference(flat, base.generation)
        _drop_inherited_onset(flat, base.generation)
        groups = {"generation": (GenerationParameters, base.generation),
                  "model": (ModelParameters, base.model),
                  "protocol": (ProtocolParameters, base.protocol)}
        known = {name for klass, _ in groups.values() for name in _fields(klass)}
        reject_unknown("scene key", set(flat) - {"rho_max_d2"}, known,
                       listed_in=f"docs/keys.md (and in OUT/{layout.SCENE.name} of any run)")
        # A hold given in steps replaces one the base gave in time, and the other way round
        # (a preset's relax_time would otherwise silently win over a user's relax_steps).
        for steps_key, time_key in HOLD_KEYS:
            if steps_key in flat and time_key not in flat:
                flat[time_key] = None
        if "rho_max_d2" in flat:
            rho0 = flat.get("reference_density", base.generation.reference_density)
            if flat.get("reference_over_onset", base.generation.reference_over_onset):
                raise InputError("rho_max_d2 needs a known rho0; with reference_over_onset "
                                 "give compaction_ratio instead")
            rho_max = flat.pop("rho_max_d2")
            if not _is_number(rho_max) or not _is_number(rho0):
                raise InputError(f"rho_max_d2 must be a number, got {rho_max!r}")
            flat["compaction_ratio"] = float(rho_max) / float(rho0)
        built = {}
        for group, (klass, current) in groups.items():
            if klass is GenerationParameters:
                values = _unresolved_generation(current, flat)
            else:
                values = {**current.to_dict(), **{k: v for k, v in flat.items()
                                                  if k in _fields(klass)}}
            built[group] = klass(**values)
        return cls(**built)

    def resolved_model(self) -> ModelParameters:
        """The fibre model as a run uses it: a ``bond_damping`` left unset takes
        :func:`derived_bond_damping`'s value (kept unset in the scene itself, so that a
        changed bead spacing or relaxation derives it again)."""
        if self.model.bond_damping is not None:
            return self.model
        return replace(self.model, bond_damping=derived_bond_damping(
            self.generation.bead_spacing, self.model.representation, self.protocol))

    @classmethod
    def preset(cls, name: str) -> "Scene":
        if name not in PRESETS:
            raise InputError(f"preset must be one of {', '.join(PRESETS)}, got {name!r}")
        return cls.from_mapping(PRESETS[name])

    @property
    def resolved(self) -> bool:
        """False while ρ0 waits for the load-bearing onset to be measured (``build`` does)."""
        return self.generation.resolved

    def with_onset(self, onset_density: float | None) -> "Scene":
        """This scene with ρ0 = ``reference_over_onset`` × ``onset_density`` (None: ρ0
        waits for an onset to be measured)."""
        return Scene(self.generation.with_onset(onset_density), self.model, self.protocol)

    def without_onset(self) -> "Scene":
        """This scene as it was before ``build`` measured the onset it sets ρ0 from (the
        scene itself if it gives ρ0 another way)."""
        if self.generation.reference_over_onset is None:
            return self
        return self.with_onset(None)

    def onset_scan(self, max_density: float | None = None,
                   min_density: float | None = None) -> "Scene":
        """The scene of this scene's onset scan (:mod:`wadsim.protocol.onset`): the same
        generation (seed and generation density included, so that the wad is the same),
        then frames at :func:`~wadsim.protocol.onset.scan_densities`, each held
        as this scene holds its frames from ρ0 on (holds ending once stalled over
        :data:`~wadsim.protocol.onset.ONSET_STALL_FRACTION` of the cap, or sooner), with
        no protocol check and no unload–reload cycles. Every ramp of the scan is driven
        as this scene drives the wad to ρ0 (``compaction_drive``): the onset belongs to
        the way the reference is made.

        ``max_density`` [d⁻²] ends the scan earlier than its default end (a scan costs
        in proportion to its frames, and an onset expected low needs no dense frames);
        the onset is then the one up to that density. ``min_density`` starts it later:
        the wad is squeezed to it in one ramp, and the frames below it, a pile's, which
        hold to their caps, are not made (a wad of short fibres whose onset is far above
        its generation density). A scan load-bearing from its first frame then brackets
        no onset: start lower."""
        g = self.generation
        densest = MAX_VOLUME_FRACTION * 4 / math.pi
        loosest = ONSET_START_FACTOR * g.generation_density
        if min_density is not None:
            loosest = check_range("min_density", min_density, loosest,
                                  densest / ONSET_SPACING, unit=" d^-2")
        if max_density is not None:
            # At least two frames: the onset's bracket needs a frame before it.
            densest = check_range("max_density", max_density, loosest * ONSET_SPACING,
                                  densest, lo_open=True, unit=" d^-2")
        densities = scan_densities(g.generation_density, densest, loosest)
        generation = replace(g, reference_over_onset=None, onset_density=None,
                             reference_density=float(densities[0]))
        protocol = replace(self.protocol, reference="unrelaxed", n_compaction_frames=0,
                           n_frames=len(densities),
                           compaction_ratio=float(densities[-1] / densities[0]),
                           protocol_check=False, n_cycles=0,
                           compression_drive=self.protocol.compaction_drive,
                           stall_fraction=min(ONSET_STALL_FRACTION,
                                              self.protocol.stall_fraction))
        return Scene(generation, self.model, protocol)

    def with_settings(self, settings: list[str]) -> "Scene":
        """Apply ``key=value`` strings (values parsed as TOML, else taken as text)."""
        parsed = {}
        for item in settings:
            key, sep, text = item.partition("=")
            if not sep or not key.strip():
                raise InputError(f"--set expects key=value, got {item!r}")
            try:
                parsed[key.strip()] = tomllib.loads(f"v = {text.strip()}")["v"]
            except tomllib.TOMLDecodeError:
                parsed[key.strip()] = text.strip()
        return self.from_mapping(parsed, base=self)

    def to_flat(self) -> dict[str, Any]:
        return {**self.generation.to_dict(), **self.model.to_dict(), **self.protocol.to_dict()}

    def to_toml(self) -> str:
        """The fully resolved scene, each key under a comment of what it is and its
        allowed values (:func:`key_table`, from the parameter classes' declarations);
        keys left unset (``None``) are written as comments."""
        meaning = {row["key"]: row["meaning"] for row in key_table(self)}
        lines = ["# wadsim scene, fully resolved (lengths in d, densities in d^-2; every "
                 "key: docs/keys.md)"]
        for title, params in (("generation", self.generation), ("model", self.model),
                              ("protocol", self.protocol)):
            lines += ["", f"[{title}]"]
            for key, value in params.to_dict().items():
                what, _, allowed = meaning[key].partition("; range ")
                lines += [f"# {line}" for line in textwrap.wrap(what, 88)]
                lines += [f"# range {allowed}"] if allowed else []
                lines.append(f"# {key} = (not set)" if value is None
                             else f"{key} = {toml_value(value)}")
        return "\n".join(lines) + "\n"

    @classmethod
    def load(cls, path, base: "Scene | None" = None) -> "Scene":
        """A scene file: its keys over ``base`` (default: the built-in scene), or over
        the preset its ``extends = "NAME"`` names (``base`` is then refused: one base).
        An empty file is refused: it would be the paper-sized default, silently."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except OSError as exc:
            raise FileFormatError(f"cannot read scene file {path}: {exc.strerror}") from exc
        except UnicodeDecodeError as exc:
            raise FileFormatError(f"scene file {path} is not UTF-8 text (a TOML file): "
                                  f"{exc.reason} at byte {exc.start}") from exc
        except tomllib.TOMLDecodeError as exc:
            raise FileFormatError(f"scene file {path} is not valid TOML: {exc}") from exc
        if not data:
            raise InputError(f"scene file {path} sets no key: it would be the paper-sized "
                             "default scene (150,000 beads, about a day); give keys, or "
                             f"`{EXTENDS_KEY} = \"smoke\"` to start from a preset")
        preset = data.pop(EXTENDS_KEY, None)
        if preset is not None:
            if base is not None:
                raise InputError(f"scene file {path} extends preset {preset!r} and a preset "
                                 "was given too (--preset): give one base")
            if not isinstance(preset, str):
                raise InputError(f"{EXTENDS_KEY} in {path} must name a preset "
                                 f"({', '.join(PRESETS)}), got {preset!r}")
            base = cls.preset(preset)
        return cls.from_mapping(data, base=base)


def require_scene(scene, name: str = "scene", optional: bool = False) -> None:
    """Refuse, in one line, what is not a :class:`Scene` where one belongs (a preset's
    name, a dict of keys): the API's most common misuse."""
    if isinstance(scene, Scene) or (optional and scene is None):
        return
    if isinstance(scene, str):
        hint = f"wadsim.Scene.preset({scene!r})" if scene in PRESETS else \
            f"wadsim.Scene.load({scene!r})"
        raise InputError(f"{name} must be a wadsim.Scene, got the string {scene!r}: give "
                         f"{hint}")
    if isinstance(scene, dict):
        raise InputError(f"{name} must be a wadsim.Scene, got a dict: give "
                         "wadsim.Scene.from_mapping(keys) (or Scene.preset(NAME)"
                         ".with_settings([...]))")
    raise InputError(f"{name} must be a wadsim.Scene, got {type(scene).__name__}")


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _reconcile_reference(flat: dict, base: GenerationParameters) -> None:
    """One source of ρ0 in ``flat`` (edited in place): a ``reference_density`` given on
    its own replaces a base's onset-relative ρ0; given with ``reference_over_onset`` (as
    a resolved scene.toml has it) it must be the value that one implies."""
    if "reference_over_onset" in flat and flat["reference_over_onset"] is None:
        # ρ0 no longer follows an onset: an onset the base had goes with that rule.
        flat.setdefault("onset_density", None)
    if "reference_density" not in flat:
        return
    if "reference_over_onset" not in flat:
        if base.reference_over_onset is not None:
            flat["reference_over_onset"] = flat["onset_density"] = None
        return
    ratio = flat["reference_over_onset"]
    onset = flat.get("onset_density", base.onset_density)
    if not _is_number(ratio) or not (onset is None or _is_number(onset)):
        return      # None, or a value the parameters' validation names and refuses
    rho0 = flat.pop("reference_density")
    implied = None if onset is None else float(ratio) * float(onset)
    if rho0 is not None and (implied is None or
                             not math.isclose(float(rho0), implied, rel_tol=1e-9)):
        raise InputError(f"reference_density {rho0} and reference_over_onset {ratio} both "
                         "set rho0: give one of them")


def _drop_inherited_onset(flat: dict, base: GenerationParameters) -> None:
    """A base's measured onset belongs to its wad: where ``flat`` changes a key that makes
    the wad (:data:`WAD_KEYS`) and gives no onset of its own, the onset is cleared, so that
    ``run`` measures it on the new wad (and says so) instead of placing ρ0 at another
    wad's onset."""
    if base.onset_density is None or "onset_density" in flat:
        return
    changed = [k for k in WAD_KEYS if k in flat and flat[k] != getattr(base, k)]
    if changed and flat.get("reference_over_onset", base.reference_over_onset) is not None:
        log.info("%s changed: the onset_density %g came with another wad and is measured "
                 "again (give onset_density to keep a value)", ", ".join(changed),
                 base.onset_density)
        flat["onset_density"] = None


def _unresolved_generation(current: GenerationParameters, flat: dict) -> dict:
    """Generation values for a rebuilt scene: a value that was derived from L_p, b or ρ0
    (box_side = 5 L_p, ...) follows a change of them; one that was set explicitly (it
    differs from its derived value, e.g. a preset's box_side) is kept, and a value given
    in ``flat`` wins over both."""
    values = current.to_dict()
    derived = derived_defaults(current.persistence_length, current.bead_spacing,
                               current.reference_density)
    if any(k in flat for k in ("persistence_length", "bead_spacing", "reference_density",
                               "reference_over_onset", "onset_density")):
        # An onset-relative ρ0 keeps the generation density: the wad must not follow ρ0.
        for key, value in derived.items():
            if key == "generation_density" and current.reference_over_onset is not None:
                continue
            if values[key] is not None and math.isclose(values[key], value, rel_tol=1e-12):
                values[key] = None
    values.update({k: v for k, v in flat.items() if k in values})
    return values


# -- the scene keys as a table (docs/keys.md's, generated so that it cannot drift) ----------


def _attribute_docs(cls) -> dict[str, str]:
    """``name: description`` of each field, from the class docstring's Attributes section."""
    text = (cls.__doc__ or "").split("Attributes\n    ----------\n", 1)[-1]
    docs: dict[str, list[str]] = {}
    name = None
    for line in text.splitlines():
        if line.startswith("    ") and not line.startswith("        ") and " : " in line:
            name = line.strip().split(" : ")[0]
            docs[name] = []
        elif name and line.startswith("        "):
            docs[name].append(line.strip())
    return {k: " ".join(v) for k, v in docs.items()}


def _summary(description: str, allowed: Range | None = None) -> str:
    """The first sentence of a field's description and its allowed values, declared in
    ``RANGES`` of its class (keys that are a choice or a switch have none)."""
    description = description.replace("``", "`")
    first = re.split(r"(?<=\.)\s+(?=[A-Z`(])", description, maxsplit=1)[0].rstrip(".")
    return f"{first}; range {allowed.text()}" if allowed is not None else first


def key_table(scene: "Scene | None" = None) -> list[dict[str, str]]:
    """One row per scene key: ``key``, ``group``, ``default`` (in ``scene``, by default
    the defaults) and ``meaning`` (with unit and range, from the parameter classes)."""
    scene = scene or Scene()
    rows = []
    for group, klass in (("generation", GenerationParameters), ("model", ModelParameters),
                         ("protocol", ProtocolParameters)):
        docs = _attribute_docs(klass)
        values = getattr(scene, group).to_dict()
        derived = derived_defaults(scene.generation.persistence_length,
                                   scene.generation.bead_spacing,
                                   scene.generation.reference_density)
        for field in fields(klass):
            value = values[field.name]
            default = "not set" if value is None else \
                f"{value!r} (derived)" if group == "generation" and field.name in derived \
                else repr(value)
            rows.append({"key": field.name, "group": group, "default": default,
                         "meaning": _summary(docs.get(field.name, ""),
                                             klass.RANGES.get(field.name))})
    return rows


def key_table_markdown() -> str:
    """The scene keys as a Markdown table (docs/keys.md's)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for row in key_table():
        meaning = row["meaning"].replace("|", "\\|")
        lines.append(f"| `{row['key']}` | {row['default']} | {meaning} |")
    aliases = ", ".join(f"`{a}` for `{k}`" for a, k in ALIASES.items())
    lines += ["", f"Also accepted: {aliases}; `rho_max_d2` for `compaction_ratio`·ρ0."]
    return "\n".join(lines) + "\n"
