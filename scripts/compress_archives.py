"""Convert archives (``wadsim archive`` folders) made before archives compressed their
per-segment table: ``segments.csv`` becomes ``segments.csv.gz`` (the same bytes inside,
with the deterministic header ``wadsim archive`` writes), checked by reading both back
before the plain file goes; a manifest, where the archive has one, is rewritten to list
the compressed file. Folders that are not archives (a run folder: it holds ``in.wad``)
are left alone.

    python scripts/compress_archives.py docs/study_fair docs/study_fair25
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import pandas as pd

from wadsim import layout
from wadsim.archive import COMPRESSED_TABLES, compress
from wadsim.fileio import atomic_write_text, check_manifest, file_digest


def convert(folder: Path) -> list[str]:
    """Compress the archive ``folder``'s plain tables; returns the names converted."""
    if (folder / layout.DECK.name).exists() or not (folder / layout.BUILD.name).is_file():
        return []
    manifest = folder / layout.TABLES_MANIFEST.name
    if manifest.is_file():
        check_manifest(manifest)             # convert only a whole, unchanged set
    done = []
    for plain, packed in COMPRESSED_TABLES.items():
        source = folder / plain
        if not source.is_file():
            continue
        target = folder / packed
        data = compress(source.read_bytes())
        tmp = target.with_name(f".{target.name}.tmp")
        tmp.write_bytes(data)
        pd.testing.assert_frame_equal(pd.read_csv(tmp, compression="gzip"),
                                      pd.read_csv(source))
        tmp.replace(target)
        if manifest.is_file():
            listed = json.loads(manifest.read_text())
            listed.pop(plain, None)
            listed[packed] = file_digest(target)
            atomic_write_text(manifest, json.dumps(listed, indent=1, sort_keys=True))
        source.unlink()
        done.append(plain)
    return done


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
                print(f"{record.parent}: {', '.join(converted)} compressed")
    print(f"{count} archives converted")
    return 0


if __name__ == "__main__":
    sys.exit(main())
