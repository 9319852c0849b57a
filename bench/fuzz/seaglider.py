"""Structure-aware fuzz cases for the Seaglider readers (`.eng`, `.log`, `.nc`; issue 12).

Every case starts from one of the shared real files (sg561 dives 2–5 `.eng` + `.log`, sg236
dive 3 `.nc`) and changes one thing:

- text (`.eng`, `.log`): one field replaced by an odd value (empty, NaN, ±inf, ±1e308, −0,
  1e-320, 2³², 25 and 400 nines, hex, text, a control byte, ...), first systematically (every
  header key, every `.eng` column, every field of every distinct `$NAME`, each odd value once),
  then at random lines; a field added or removed; a header line removed, repeated or with
  `%columns` / `%start` damaged; a line removed, repeated or swapped; truncation at every line
  boundary and inside lines; byte flips;
- `.nc`: one of the variables the reader uses (and the `start_time` attribute) given an odd
  value in one element or all, deleted, turned into text, another dtype, another shape, or
  other units (written with h5py, so the HDF5 stays valid around the damage); or the HDF5
  structure damaged: bytes flipped or zeroed in and after the object headers, B-trees, heaps
  and the superblock (found by their signatures), and truncation at each of those offsets and
  at random ones.

``run`` feeds one case through ``read_glider_files`` (which reads the file with its partner:
a mutated `.eng` with its own real `.log`, a mutated `.log` with its own real `.eng`) and, for
a `.log` that got through, also through every derived `LogRecord` property. A case's `data`
is its file's bytes, or the path of a file holding them (the runner may write it); its name
starts with "<kind>:<stem>:" so that run knows the partner.
"""

from __future__ import annotations

import functools
import io
import os
import random
import re
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from bench.fuzz import Case
from lbl_estimator.glider_dives import read_glider_files
from lbl_estimator.readers.seaglider import read_log

__all__ = ["FORMAT", "cases", "prepare", "run"]

FORMAT = "seaglider"

DATA_DIR = Path(
    os.environ.get(
        "LBL_SEAGLIDER_DATA",
        Path(__file__).resolve().parents[3] / "shared" / "data" / "seaglider",
    )
)
SG561 = ("p5610002", "p5610003", "p5610004", "p5610005")
NC_STEM = "p2360003"

ODD_TEXT = (
    "",
    "nan",
    "NaN",
    "-nan",
    "inf",
    "-inf",
    "Infinity",
    "1e308",
    "-1e308",
    "1e309",
    "-0",
    "0",
    "-1",
    "1e-320",
    "4294967296",
    "9" * 25,
    "9" * 400,
    "0x1F",
    "1_0",
    "abc",
    "\u0661\u0662",
    "+",
    ".",
    "1e",
    "1.2.3",
    "\x00",
    " ",
)
ODD_FLOATS = (np.nan, np.inf, -np.inf, 1e308, -1e308, 0.0, -0.0, 1e-308, 4.3e9, -1.0)
ODD_INTS = (0, -1, 2**31 - 1, -(2**31), 999_999_999)
NC_VARIABLES = (
    "eng_elaps_t",
    "eng_depth",
    "eng_head",
    "eng_pitchAng",
    "eng_rollAng",
    "magnetic_variation",
    "log_ID",
    "log_DIVE",
    "log_gps_time",
    "log_gps_lat",
    "log_gps_lon",
    "log_gps_hdop",
    "log_gps_first_fix_time",
    "log_gps_final_fix_time",
    "log_gps_magvar",
    "depth_avg_curr_north",
    "depth_avg_curr_east",
    "ctd_time",
    "ctd_depth",
    "temperature",
    "salinity",
    "sound_velocity",
    "log_HD_A",
    "log_HD_B",
    "log_HD_C",
    "log_MASS",
    "log_RHO",
    "sg_cal_hd_s",
    "sg_cal_glider_length",
)
HDF5_SIGNATURES = (b"\x89HDF", b"OHDR", b"OCHK", b"TREE", b"BTHD", b"BTLF", b"FRHP", b"FHDB")


@functools.cache
def _originals() -> dict[tuple[str, str], bytes]:
    """The real files' bytes by (stem, suffix)."""
    files = {
        (stem, suffix): (DATA_DIR / f"{stem}{suffix}").read_bytes()
        for stem in SG561
        for suffix in (".eng", ".log")
    }
    files[(NC_STEM, ".nc")] = (DATA_DIR / f"{NC_STEM}.nc").read_bytes()
    return files


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _join(lines: list[bytes]) -> bytes:
    return b"\n".join(lines)


def _fields(line: bytes, suffix: str) -> tuple[list[bytes], bytes]:
    """A line's fields and their separator (`.eng` data: spaces; headers and `.log`: commas
    after the key)."""
    if suffix == ".log" or line.startswith(b"%"):
        return line.split(b","), b","
    return line.split(b" "), b" "


def _replace_field(line: bytes, suffix: str, index: int, value: bytes) -> bytes:
    fields, separator = _fields(line, suffix)
    if line.startswith(b"%") and b":" in fields[0] and index == 0:
        key, _, rest = fields[0].partition(b":")
        fields[0] = key + b": " + value if rest else fields[0]
    else:
        fields[index % len(fields)] = value
    return separator.join(fields)


# -- text cases ------------------------------------------------------------------------------


def _systematic_text() -> Iterator[Case]:
    """Each distinct field position (header key, `.eng` column, `$NAME` field) × each odd value,
    once; then truncation at every line boundary of every file."""
    seen: set[tuple[str, bytes, int]] = set()
    for stem in SG561:
        for suffix in (".eng", ".log"):
            lines = _lines(_originals()[(stem, suffix)])
            for number, line in enumerate(lines):
                fields, _ = _fields(line, suffix)
                key = (
                    line.split(b",")[0].split(b":")[0]
                    if suffix == ".log" or line.startswith(b"%")
                    else b"row"
                )
                for index in range(len(fields)):
                    if (suffix, key, index) in seen:
                        continue
                    seen.add((suffix, key, index))
                    for value in ODD_TEXT:
                        mutated = list(lines)
                        mutated[number] = _replace_field(line, suffix, index, value.encode("utf-8"))
                        label = key.decode("ascii", "replace")
                        yield Case(
                            f"{suffix[1:]}:{stem}:{label}.{index}:{value[:12]!r}",
                            _join(mutated),
                            suffix,
                        )
    for stem in SG561:
        for suffix in (".eng", ".log"):
            original = _originals()[(stem, suffix)]
            offset = 0
            for number, line in enumerate(_lines(original)):
                offset += len(line) + 1
                yield Case(
                    f"{suffix[1:]}:{stem}:truncate@line{number + 1}", original[:offset], suffix
                )


def _random_text(rng: random.Random) -> Case:
    stem, suffix = rng.choice(SG561), rng.choice((".eng", ".log"))
    original = _originals()[(stem, suffix)]
    lines = _lines(original)
    number = rng.randrange(len(lines))
    line = lines[number]
    operation = rng.randrange(9)
    fields, separator = _fields(line, suffix)
    if operation <= 2:
        value = rng.choice(ODD_TEXT)
        lines[number] = _replace_field(
            line, suffix, rng.randrange(len(fields)), value.encode("utf-8")
        )
        name = f"field@{number + 1}:{value[:12]!r}"
    elif operation == 3:
        extra = rng.choice(ODD_TEXT).encode("utf-8")
        lines[number] = separator.join([*fields, extra])
        name = f"field-added@{number + 1}"
    elif operation == 4:
        del fields[rng.randrange(len(fields))]
        lines[number] = separator.join(fields)
        name = f"field-removed@{number + 1}"
    elif operation == 5:
        choice = rng.randrange(3)
        if choice == 0:
            del lines[number]
        elif choice == 1:
            lines.insert(number, line)
        else:
            other = rng.randrange(len(lines))
            lines[number], lines[other] = lines[other], lines[number]
        name = f"line-{('removed', 'repeated', 'swapped')[choice]}@{number + 1}"
    elif operation == 6:
        header = [
            i for i, text in enumerate(lines) if text.startswith((b"%", b"start", b"$ID", b"$DIVE"))
        ]
        number = rng.choice(header) if header else number
        key = lines[number].split(b":")[0].split(b",")[0]
        damage = rng.choice(
            (b"", b"%columns: elaps_t,depth", b"%start: 1 2 3", b"%columns: ,,", b"$ID,-5")
        )
        lines[number] = damage
        name = f"header:{key.decode('ascii', 'replace')}"
    elif operation == 7:
        cut = rng.randrange(len(original) + 1)
        return Case(f"{suffix[1:]}:{stem}:truncate@byte{cut}", original[:cut], suffix)
    else:
        data = bytearray(original)
        for _ in range(rng.randrange(1, 4)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return Case(f"{suffix[1:]}:{stem}:byte-flip", bytes(data), suffix)
    return Case(f"{suffix[1:]}:{stem}:{name}", _join(lines), suffix)


# -- .nc cases -------------------------------------------------------------------------------


def _with_h5py(mutate: Callable[[object], None]) -> bytes:
    """The real `.nc` with one change made through h5py (so the rest stays valid HDF5)."""
    import h5py  # noqa: PLC0415 (import cost only for .nc cases)

    buffer = io.BytesIO(_originals()[(NC_STEM, ".nc")])
    with h5py.File(buffer, "r+") as nc:
        mutate(nc)
    return buffer.getvalue()


def _delete_variable(name: str) -> Callable[[Any], None]:
    def mutate(nc: Any) -> None:
        del nc[name]

    return mutate


def _replace_variable(name: str, values) -> Callable[[object], None]:
    def mutate(nc) -> None:
        units = nc[name].attrs.get("units")
        del nc[name]
        nc[name] = values
        if units is not None:
            nc[name].attrs["units"] = units

    return mutate


def _variable_case(rng: random.Random) -> Case:
    name = rng.choice(NC_VARIABLES)
    original = _variable_values(name)
    integer = original.dtype.kind in "iu"
    operation = rng.randrange(8)
    if operation <= 1:
        flat = original.copy().reshape(-1)
        odd = rng.choice(ODD_INTS if integer else ODD_FLOATS)
        where = rng.randrange(flat.size) if operation == 0 else slice(None)
        flat[where] = odd
        label = f"value@{where if operation == 0 else 'all'}={odd!r}"
        mutate = _replace_variable(name, flat.reshape(original.shape))
    elif operation == 2:
        label, mutate = "deleted", _delete_variable(name)
    elif operation == 3:
        label, mutate = "text", _replace_variable(name, np.full(original.shape, b"12.5"))
    elif operation == 4:
        kind = rng.choice(("bool", "complex", "int8"))
        with np.errstate(invalid="ignore"):  # NaN to int8 is part of the damage
            changed = original.astype(kind)
        label, mutate = f"dtype={kind}", _replace_variable(name, changed)
    elif operation == 5:
        shapes = {
            "empty": original.reshape(-1)[:0],
            "2-d": np.stack([original.reshape(-1)] * 2, axis=1),
            "scalar": original.reshape(-1)[0],
            "longer": np.concatenate([original.reshape(-1), original.reshape(-1)[:3]]),
            "shorter": original.reshape(-1)[:-1],
        }
        shape = rng.choice(sorted(shapes))
        label, mutate = f"shape={shape}", _replace_variable(name, shapes[shape])
    elif operation == 6:
        units = rng.choice((b"m", b"", b"\xff\xfe", "degrees\u00b0"))

        def mutate(nc, units=units) -> None:
            nc[name].attrs["units"] = units

        label = f"units={units!r}"
    else:
        value = rng.choice((None, np.nan, np.inf, "2023", np.array([1.0, 2.0]), 1e308))
        name = "start_time"

        def mutate(nc, value=value) -> None:
            if value is None:
                del nc.attrs["start_time"]
            else:
                nc.attrs["start_time"] = value

        label = f"attribute={value!r}"
    return Case(f"nc:{NC_STEM}:{name}:{label}", _with_h5py(mutate), ".nc")


@functools.cache
def _variable_values(name: str) -> np.ndarray:
    import h5py  # noqa: PLC0415 (import cost only for .nc cases)

    with h5py.File(io.BytesIO(_originals()[(NC_STEM, ".nc")]), "r") as nc:
        return np.asarray(nc[name][()])


@functools.cache
def _structure_offsets() -> tuple[int, ...]:
    data = _originals()[(NC_STEM, ".nc")]
    offsets: set[int] = set()
    for signature in HDF5_SIGNATURES:
        offsets.update(m.start() for m in re.finditer(re.escape(signature), data))
    return tuple(sorted(offsets))


def _structure_case(rng: random.Random) -> Case:
    data = bytearray(_originals()[(NC_STEM, ".nc")])
    offsets = _structure_offsets()
    at = rng.choice(offsets) + rng.randrange(96) if rng.random() < 0.8 else rng.randrange(len(data))
    at = min(at, len(data) - 1)
    operation = rng.randrange(3)
    if operation == 0:
        data[at] ^= 1 << rng.randrange(8)
        return Case(f"nc:{NC_STEM}:flip@{at}", bytes(data), ".nc")
    if operation == 1:
        data[at : at + 16] = bytes(len(data[at : at + 16]))
        return Case(f"nc:{NC_STEM}:zero16@{at}", bytes(data), ".nc")
    cut = rng.choice(offsets) if rng.random() < 0.5 else rng.randrange(len(data))
    return Case(f"nc:{NC_STEM}:truncate@{cut}", bytes(data[:cut]), ".nc")


# -- the interface ---------------------------------------------------------------------------


def prepare() -> None:
    """Read the real files and find the HDF5 structures of the `.nc` before any case is timed."""
    _structure_offsets()


def cases(seed: int) -> Iterator[Case]:
    """Endless cases, deterministic for a seed: the systematic text cases interleaved with
    random text, `.nc` variable and `.nc` structure cases (weights 3 : 3 : 2 : 2)."""
    rng = random.Random(seed)
    systematic = _systematic_text()
    makers = (
        lambda: next(systematic, None) or _random_text(rng),
        lambda: _random_text(rng),
        lambda: _variable_case(rng),
        lambda: _structure_case(rng),
    )
    while True:
        yield rng.choices(makers, weights=(3, 3, 2, 2))[0]()


def run(case: Case) -> object:
    """Feed one case to the real readers: the file (with its real partner for `.eng`/`.log`)
    through read_glider_files, and a `.log` also through every LogRecord property."""
    stem = case.name.split(":")[1]
    data = case.data if isinstance(case.data, bytes) else Path(case.data).read_bytes()
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"{stem}{case.suffix}"
        path.write_bytes(data)
        partner = {".eng": ".log", ".log": ".eng"}.get(case.suffix)
        if partner is not None:
            (Path(folder) / f"{stem}{partner}").write_bytes(_originals()[(stem, partner)])
        record = read_glider_files([folder])
        if case.suffix == ".log":
            log = read_log(path)
            _ = (log.glider_id, log.dive_number, log.transponder, log.flight_model)
            _ = log.magnetic_variation_deg
        return record
