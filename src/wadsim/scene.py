"""Validated scene parameters. Reduced units: lengths in fibre diameters d, densities in d⁻².

One frozen dataclass per concern; each checks every field once, at construction, and says
which parameter is wrong and what range it must lie in.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from .errors import FileFormatError, InputError
from .fibres.parameters import GenerationParameters, derived_defaults
from .model.calibration import ModelParameters
from .protocol.onset import ONSET_STALL_FRACTION, scan_densities
from .protocol.parameters import ProtocolParameters
from .validation import reject_unknown

# -- the whole scene -----------------------------------------------------------------------


#: Largest fibre volume fraction a compression may reach. Beyond ~0.5 fibres of round
#: cross-section are packed solid (the Toll regime and past it), contacts cover much of
#: the surface and Hertz contacts of bead pairs no longer describe them.
MAX_VOLUME_FRACTION = 0.5

#: Hold lengths that can be given in steps or in time (the time, when given, is used).
HOLD_KEYS = (("relax_steps", "relax_time"), ("compaction_relax_steps", "compaction_relax_time"))

#: Scene keys that name a value differently from the parameter objects (the paper's names).
ALIASES = {"rho0_d2": "reference_density"}

#: Presets: only what differs from the defaults. ``paper`` uses L_p = 50 d, for which the
#: paper's proportions give a wad at ρ0 = 2.93e-3 d⁻² of height 1.6 L (H0/L = 12/(ρ0 L_p²)):
#: long enough for 1500 L_p of fibre to be representative, small enough (150,000 beads at
#: b = d/2) to run on a workstation.
PRESETS: dict[str, dict] = {
    # A mat rather than a wad: at 67x the paper's density (contacts every ~3 d) a box of
    # 2 L_p side with 800 d of fibre is a connected network, small enough to build, run and
    # analyse in minutes. rho0 is 1.5x the load-bearing onset measured on this wad
    # (`python -m wadsim onset --preset smoke --seeds 0 1 2 3 4`, docs/onset.md: onsets
    # 0.078-0.131, mean 0.104; 0.131 is where every seed carries load), so that the
    # reference is a loaded network; three compaction frames below it, held as long as the
    # scan holds its frames, show the onset in the run's own transmission curve. Holds of
    # up to 60,000 steps let the frames after onset settle; before rho0 the bottom punch
    # feels little, so 10,000 suffice. Near the onset no relaxation settles a frame within
    # its hold and the methods end at S many times apart (docs/relaxation.md): the
    # protocol check holds every frame from rho0 on again with the other relaxation, so
    # that each carries that uncertainty.
    "smoke": dict(persistence_length=10.0, box_side=20.0, total_length=800.0,
                  bead_spacing=1.0, generation_density=0.05, reference_over_onset=1.5,
                  onset_density=0.1308, compaction_ratio=2.0, n_frames=6,
                  n_compaction_frames=3, punch_speed=0.003, relax_steps=60000,
                  compaction_relax_steps=10000, relax_iterations=2, thermo_every=500,
                  protocol_check=True),
    # small and paper follow the accuracy benchmark (README, docs/bench/): b = d/2, bpm, full
    # axial stiffness, Cundall damping 0.5, settle tolerance 2 %, dt = 0.4·b (mean S error
    # 1.2 % / 1.9 % on the small / large woodpile, floors 3.4 % / 2.0 %; 3x faster; the
    # largest timestep measured, 1.25x below the 0.5·b stability limit of free chains, and
    # no wad run there blew up) and punch speed 0.01 (4.4 % / 3.4 %; 1.5x on wads; 0.02 is
    # unmeasured). They squeeze affinely (compaction_drive and compression_drive): their
    # boxes are 5 L_p wide, where a punch sweeps a loose frictionless wad into a layer
    # ahead of it (docs/onset.md), and on the README's study A the affine squeeze settled
    # 9 of 12 frames from rho0 where the punch at the same dt settled 7, at 0.48-0.67 of
    # its steps per settled frame (two seeds, docs/relaxation.md). The bead spacing is the
    # one knob with a systematic error: loaded crossings of bead chains sink
    # 1 - sqrt(1 - b²/2) d into each other's grooves, which shifts S(ρ) along ρ (woodpile:
    # 3-4 % in ρ between b = d/3 and d/2, 5 % for 2d/3, 16-21 % for d). d/3, the finest
    # allowed, costs 2x d/2 and still leaves 2.8 % of d.
    # Holds of up to 6000 time units (30,000 steps at dt = 0.2), given in time so that a
    # study of b or dt keeps them; near the onset of load transmission even these do not
    # settle, and frames say so.
    "small": dict(persistence_length=20.0, total_length=6000.0, bead_spacing=0.5,
                  compaction_ratio=10.0, n_frames=16, punch_speed=0.01, relax_time=6000.0,
                  timestep_fraction=0.4, compaction_drive="affine",
                  compression_drive="affine"),
    # The fair study's scene (docs/results.md): small's box (L = 5 L_p = 100 d) with 5x
    # its fibre (30,000 d) at b = d, rho0 at 1.5x the load-bearing onset measured on it
    # (0.0262, the affine onset of seed 1), compressed to 5 rho0. Holds from rho0 on are
    # viscous and may stall only after one period of the wad's slowest wave (23,000 tau
    # at rho0), under a cap above it; the ramps are Cundall
    # (viscous ramps blew up at dt 0.4 b), and bond damping keeps the chains' zig-zag from
    # growing in the weakly damped holds (it blew a hold up at 4.2 rho0 without):
    # docs/relaxation.md (v), (vi).
    "fair": dict(persistence_length=20.0, total_length=30000.0, bead_spacing=1.0,
                 generation_density=0.02, n_compaction_frames=0, reference_over_onset=1.5,
                 onset_density=0.0261625565300598, compaction_ratio=5.0, n_frames=10,
                 punch_speed=0.01, relax_time=30000.0, timestep_fraction=0.4,
                 compaction_drive="affine", compression_drive="affine",
                 relaxation="viscous", ramp_relaxation="cundall", stall_wave_periods=1.0,
                 bond_damping=0.05),
    # The paper's stated numbers: its build says that at its rho0 the fibres of this L_p
    # have ~1 contact each, too few to carry load (docs/onset.md).
    "paper": dict(persistence_length=50.0, bead_spacing=0.5, compaction_ratio=10.0,
                  n_frames=24, punch_speed=0.01, relax_time=6000.0, timestep_fraction=0.4,
                  compaction_drive="affine", compression_drive="affine"),
    # The smallest change that gives the paper's wad a loaded reference: rho0 at 1.5x its
    # measured onset (expected at 0.005-0.013, from the onsets measured in contacts per
    # fibre: rho0 2.5-7x the paper's), generated below that. Measure the onset first
    # (`python scripts/reproduce_paper.py --preset paper_loaded --onset-only`: hours here)
    # and give it as onset_density, or build measures it on each wad.
    "paper_loaded": dict(persistence_length=50.0, bead_spacing=0.5, compaction_ratio=8.0,
                         generation_density=0.004, reference_over_onset=1.5, n_frames=24,
                         punch_speed=0.01, relax_time=6000.0, timestep_fraction=0.4,
                         compaction_drive="affine", compression_drive="affine",
                         protocol_check=True),
}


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
                flat[canonical] = item
        if "rho_max_d2" in flat and "compaction_ratio" in flat:
            raise InputError("compaction_ratio and rho_max_d2 both set the final density: "
                             "give one of them")
        base = base or cls()
        _reconcile_reference(flat, base.generation)
        groups = {"generation": (GenerationParameters, base.generation),
                  "model": (ModelParameters, base.model),
                  "protocol": (ProtocolParameters, base.protocol)}
        known = {name for klass, _ in groups.values() for name in _fields(klass)}
        reject_unknown("scene key", set(flat) - {"rho_max_d2"}, known)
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
            flat["compaction_ratio"] = float(flat.pop("rho_max_d2")) / float(rho0)
        built = {}
        for group, (klass, current) in groups.items():
            if klass is GenerationParameters:
                values = _unresolved_generation(current, flat)
            else:
                values = {**current.to_dict(), **{k: v for k, v in flat.items()
                                                  if k in _fields(klass)}}
            built[group] = klass(**values)
        return cls(**built)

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

    def onset_scan(self) -> "Scene":
        """The scene of this scene's onset scan (:mod:`wadsim.protocol.onset`): the same
        generation (seed and generation density included, so that the wad is the same),
        then frames at :func:`~wadsim.protocol.onset.scan_densities`, each held
        as this scene holds its frames from ρ0 on (holds ending once stalled over
        :data:`~wadsim.protocol.onset.ONSET_STALL_FRACTION` of the cap, or sooner), with
        no protocol check and no unload–reload cycles. Every ramp of the scan is driven
        as this scene drives the wad to ρ0 (``compaction_drive``): the onset belongs to
        the way the reference is made."""
        g = self.generation
        densities = scan_densities(g.generation_density, MAX_VOLUME_FRACTION * 4 / math.pi)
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
        """The fully resolved scene; keys left unset (``None``) are written as comments."""
        lines = ["# wadsim scene, fully resolved (lengths in d, densities in d^-2)"]
        for title, params in (("generation", self.generation), ("model", self.model),
                              ("protocol", self.protocol)):
            lines += ["", f"[{title}]"]
            for key, value in params.to_dict().items():
                if value is None:
                    lines.append(f"# {key} = (not set: see the documentation)")
                elif isinstance(value, str):
                    lines.append(f'{key} = "{value}"')
                elif isinstance(value, bool):
                    lines.append(f"{key} = {str(value).lower()}")
                else:
                    lines.append(f"{key} = {value!r}")
        return "\n".join(lines) + "\n"

    @classmethod
    def load(cls, path) -> "Scene":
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
        return cls.from_mapping(data)


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _reconcile_reference(flat: dict, base: GenerationParameters) -> None:
    """One source of ρ0 in ``flat`` (edited in place): a ``reference_density`` given on
    its own replaces a base's onset-relative ρ0; given with ``reference_over_onset`` (as
    a resolved scene.toml has it) it must be the value that one implies."""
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


# -- the scene keys as a table (the README's, generated so that it cannot drift) ------------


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


def _summary(description: str) -> str:
    """The first sentence and the allowed range of a field's description."""
    description = description.replace("``", "`")
    first = re.split(r"(?<=\.)\s+(?=[A-Z`(])", description, maxsplit=1)[0].rstrip(".")
    found = re.search(r"Range ((?:0 or )?[\[(][^\])]*[\])])", description)
    return first + (f"; range {found.group(1)}" if found and found.group(1) not in first
                    else "")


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
                         "meaning": _summary(docs.get(field.name, ""))})
    return rows


def key_table_markdown() -> str:
    """The scene keys as a Markdown table (the README's)."""
    lines = ["| key | default | meaning |", "|---|---|---|"]
    for row in key_table():
        meaning = row["meaning"].replace("|", "\\|")
        lines.append(f"| `{row['key']}` | {row['default']} | {meaning} |")
    aliases = ", ".join(f"`{a}` for `{k}`" for a, k in ALIASES.items())
    lines += ["", f"Also accepted: {aliases}; `rho_max_d2` for `compaction_ratio`·ρ0."]
    return "\n".join(lines) + "\n"
