"""Convert archives (``wadsim archive`` folders) made before archives packed their detail
tables into today's layout (docs/formats.md, "Archives"): ``crossings.csv.gz`` becomes
``crossings.npz`` (the archived columns), ``frames/contacts.NNNN.dump.gz`` becomes
``frames/contacts.NNNN.npz``, and ``segments.csv.gz`` (or a plain ``segments.csv``) goes
where the crossings it is recomputed from are kept, else becomes ``segments.npz``. Each
conversion is checked by reading both back (the segments recomputed from the packed
crossings against the old table, to float32 precision) before the old file goes; the
manifest, where the archive has one, is rewritten to list the new files. A
``crossings.npz`` with columns the archive no longer keeps is packed again without them.
Folders that are not archives (a run folder: it holds ``in.wad``) are left alone. An
archive made before archives kept snapshots has no atom positions, and none can be made
for it.

    python scripts/compress_archives.py docs
"""

from __future__ import annotations

import argparse
import gzip
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from wadsim import layout
from wadsim.archive import (ARCHIVED_CROSSING_COLUMNS, pack_contacts, pack_table,
                            read_contacts, read_crossings, read_packed_table, read_segments)
from wadsim.fileio import atomic_write_text, check_manifest, file_digest
from wadsim.lammps.dumps import read_pairs_dump

OLD_SEGMENTS = ("segments.csv.gz", "segments.csv")
OLD_CROSSINGS = ("crossings.csv.gz", "crossings.csv")
OLD_CONTACTS = "frames/contacts.*.dump.gz"
#: float32 keeps ~7 digits: a value to 1e-6 of itself, and a contour position (or the
#: length between two, recomputed from them) of up to 10^4 d to 1e-3 d: what the packed
#: tables are compared with the old ones to.
FLOAT32_RTOL, CONTOUR_ATOL_D = 1e-6, 1e-3
CONTOUR_COLUMNS = ("s_a_over_d", "s_b_over_d", "s_start_over_d", "s_end_over_d",
                   "length_over_d")


def _first(folder: Path, names: tuple[str, ...]) -> Path | None:
    return next((folder / n for n in names if (folder / n).is_file()), None)


def _check_same(new: pd.DataFrame, old: pd.DataFrame, what: str) -> None:
    """Stop unless ``new`` (read back from its packed file, float32) is ``old``."""
    if list(new.columns) != list(old.columns) or len(new) != len(old):
        raise SystemExit(f"{what}: the packed table does not have the old one's shape")
    for column in old.columns:
        a, b = new[column].to_numpy(), old[column].to_numpy()
        if np.issubdtype(b.dtype, np.floating):
            ok = np.allclose(a, b, rtol=FLOAT32_RTOL,
                             atol=CONTOUR_ATOL_D if column in CONTOUR_COLUMNS else 0.0)
        else:
            ok = np.array_equal(a.astype(b.dtype), b)
        if not ok:
            raise SystemExit(f"{what}: column {column} differs after packing")


def convert(folder: Path) -> list[str]:
    """Convert the archive ``folder``; returns the old names it replaced."""
    if (folder / layout.DECK.name).exists() or not (folder / layout.BUILD.name).is_file():
        return []
    manifest = folder / layout.TABLES_MANIFEST.name
    if manifest.is_file():
        check_manifest(manifest)             # convert only a whole, unchanged set
    new: dict[str, bytes] = {}
    gone: list[Path] = []
    crossings = _first(folder, OLD_CROSSINGS)
    if crossings is not None:
        old = pd.read_csv(crossings)[list(ARCHIVED_CROSSING_COLUMNS)]
        new[layout.CROSSINGS_PACKED.name] = pack_table(old)
        gone.append(crossings)
    old_contacts = {}                  # frame: the old dump as read, to check against
    for dump in sorted(folder.glob(OLD_CONTACTS)):
        k = int(dump.name.split(".")[1])
        with tempfile.TemporaryDirectory() as scratch:
            plain = Path(scratch) / f"contacts.{k:04d}.dump"
            plain.write_bytes(gzip.decompress(dump.read_bytes()))
            new[layout.CONTACTS_PACKED(k)] = pack_contacts(plain)
            old_contacts[k] = read_pairs_dump(plain)
        gone.append(dump)
    # Packed crossings of an earlier layout that kept more columns than the archive now does.
    packed = folder / layout.CROSSINGS_PACKED.name
    trimmed = None
    if crossings is None and packed.is_file():
        kept = read_packed_table(packed)
        dropped = [c for c in kept.columns if c not in ARCHIVED_CROSSING_COLUMNS]
        if dropped:
            trimmed = kept[list(ARCHIVED_CROSSING_COLUMNS)]
            new[packed.name] = pack_table(trimmed)
    segments = _first(folder, OLD_SEGMENTS)
    if segments is not None:
        if crossings is None:
            new[layout.SEGMENTS_PACKED.name] = pack_table(pd.read_csv(segments))
        gone.append(segments)
    if not gone and trimmed is None:
        return []
    with tempfile.TemporaryDirectory() as scratch:       # check before anything goes
        trial = Path(scratch)
        for name, data in new.items():
            (trial / name).parent.mkdir(parents=True, exist_ok=True)
            (trial / name).write_bytes(data)
        if crossings is not None:
            _check_same(read_crossings(trial), pd.read_csv(crossings)[
                list(ARCHIVED_CROSSING_COLUMNS)], str(crossings))
        if trimmed is not None:
            _check_same(read_crossings(trial), trimmed, str(packed))
        if segments is not None:
            recomputed = read_segments(trial) if crossings is not None \
                else read_packed_table(trial / layout.SEGMENTS_PACKED.name)
            _check_same(recomputed, pd.read_csv(segments), str(segments))
        for k, reference in old_contacts.items():
            packed = read_contacts(trial, k)
            if not (np.array_equal(packed.i, reference.i) and
                    np.allclose(packed.force, reference.force, rtol=FLOAT32_RTOL, atol=0.0)):
                raise SystemExit(f"{folder / layout.CONTACTS_PACKED(k)}: contacts differ "
                                 "after packing")
    for name, data in new.items():
        target = folder / name
        tmp = target.with_name(f".{target.name}.tmp")
        tmp.write_bytes(data)
        tmp.replace(target)
    if manifest.is_file():
        listed = json.loads(manifest.read_text())
        for path in gone:
            listed.pop(path.relative_to(folder).as_posix(), None)
        listed.update({name: file_digest(folder / name) for name in new})
        atomic_write_text(manifest, json.dumps(listed, indent=1, sort_keys=True))
    for path in gone:
        path.unlink()
    return [path.relative_to(folder).as_posix() for path in gone] + \
        ([f"{packed.name} (without {', '.join(dropped)})"] if trimmed is not None else [])


def main() -> int:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("roots", nargs="+", type=Path, help="folders searched for archives")
    args = parser.parse_args()
    count = 0
    for root in args.roots:
        for record in sorted(root.rglob(layout.BUILD.name)):
            converted = convert(record.parent)
            if converted:
                count += 1
                print(f"{record.parent}: {', '.join(converted)} packed")
    print(f"{count} archives converted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
