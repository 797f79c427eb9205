"""BVH files: the skeleton and motion dataclasses, a vectorised reader and a standard writer.

The reader accepts any channel order and any subset of channels per joint (CMU / MotionBuilder, Blender,
Mixamo / Truebones and GENEA layouts: tests/motion/test_bvh_styles.py), End Sites or none, tabs, spaces or
both, CRLF or CR-only line ends, UTF-8 or UTF-16 with its mark, a DOS end-of-file mark or NUL padding,
trailing blanks, scientific notation; the motion block is parsed by numpy's C text
parser, so an hour of 60 FPS capture reads in seconds. Undefined values ("nan", MSVC's "1.#QNAN") and frame
lines of the wrong length are refused with the line number and the joint channel.

Joint names: the reader keeps a name with blanks ("Bip01 L Thigh", as 3ds Max Biped exports write) as the
rest of its line with each run of blanks made one space; the writer prints each run of blanks as "_", since
three.js BVHLoader, bvh-python and PyMO take only the first word of the name and would rename and merge
such bones. Colons ("mixamorig:Hips") are kept.

The writer prints the layout Blender, three.js BVHLoader and the GENEA tools expect (HIERARCHY / ROOT /
JOINT / End Site / MOTION, tab indentation, the skeleton's own channel order) and a frame time that
round-trips exactly (tests/motion/test_bvh_consumers.py runs three.js on it when node and three are there).
"""

from __future__ import annotations

import io
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.errors import InvalidMotion

# Canonical channel names; files differ in case ("xrotation", "XROTATION"), so we normalise on read.
CHANNEL_NAMES = tuple(f"{axis}{kind}" for kind in ("position", "rotation") for axis in "XYZ")
_CANONICAL = {name.lower(): name for name in CHANNEL_NAMES}
_FRAMES = re.compile(r"^[ \t]*Frames[ \t]*:[ \t]*(\S*)[ \t]*\r?$", re.IGNORECASE | re.MULTILINE)
_FRAME_TIME = re.compile(r"^[ \t]*Frame[ \t]+Time[ \t]*:[ \t]*(\S*)[ \t]*\r?$", re.IGNORECASE | re.MULTILINE)
_MOTION = re.compile(r"^[ \t]*MOTION[ \t]*\r?$", re.MULTILINE | re.IGNORECASE)
_MOTION_BYTES = re.compile(rb"^[ \t]*MOTION[ \t]*\r?$", re.MULTILINE | re.IGNORECASE)
_NON_SPACE = re.compile(rb"\S")
_BLANKS = re.compile(r"\s+")
_FRAME_TIME_BYTES = re.compile(rb"^[ \t]*Frame[ \t]+Time[ \t]*:[^\n]*", re.IGNORECASE | re.MULTILINE)
MAX_DEPTH = 256  # joints from the root to the deepest one; real rigs (fingers, tails) stay well under 100


@dataclass
class Joint:
    """One joint of a BVH hierarchy; ``parent`` indexes ``Skeleton.joints`` (-1 for the root)."""

    name: str
    parent: int
    offset: np.ndarray  # (3,) in the file's units (cm for GENEA)
    channels: tuple[str, ...]  # e.g. ("Xposition", ..., "Zrotation", "Xrotation", "Yrotation")
    end_site: np.ndarray | None = None  # (3,) offset of the End Site, or None

    @property
    def rotation_order(self) -> str:
        """Axes of the rotation channels in file order, e.g. "ZXY" (BVH: intrinsic, R = Rz·Rx·Ry)."""
        return "".join(c[0] for c in self.channels if c.endswith("rotation"))

    @property
    def position_axes(self) -> str:
        """Axes of the position channels in file order, e.g. "XYZ" ("" when the joint has none)."""
        return "".join(c[0] for c in self.channels if c.endswith("position"))


@dataclass
class Skeleton:
    """A BVH hierarchy in file (depth-first) order, so every parent comes before its children."""

    joints: list[Joint]
    _by_name: dict[str, int] = field(init=False, repr=False, compare=False)
    _starts: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._by_name = {j.name: i for i, j in enumerate(self.joints)}
        counts = [len(j.channels) for j in self.joints]
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(int)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    @property
    def channel_count(self) -> int:
        """Total number of channels: the width of ``Motion.values``."""
        return int(self._starts[-1])

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; raises InvalidMotion naming the joint when absent."""
        try:
            return self._by_name[name]
        except KeyError:
            raise InvalidMotion(f"the skeleton has no joint named {name!r}") from None

    def channel_slice(self, joint: int) -> slice:
        """Columns of ``Motion.values`` that hold joint ``joint``'s channels."""
        return slice(int(self._starts[joint]), int(self._starts[joint + 1]))

    def channel_index(self, joint: int, channel: str) -> int:
        """Column of one channel of one joint (e.g. ``channel_index(0, "Yposition")``)."""
        j = self.joints[joint]
        if channel not in j.channels:
            raise InvalidMotion(f"joint {j.name!r} has no {channel} channel (it has {', '.join(j.channels)})")
        return int(self._starts[joint]) + j.channels.index(channel)

    def same_layout(self, other: Skeleton) -> bool:
        """True when names, parents and channels match (offsets may differ), so values are interchangeable."""
        return len(self.joints) == len(other.joints) and all(
            a.name == b.name and a.parent == b.parent and a.channels == b.channels
            for a, b in zip(self.joints, other.joints)
        )


@dataclass
class Motion:
    """Frames of channel values on a skeleton: ``values`` is (frames, channel_count) float64, file order."""

    skeleton: Skeleton
    frame_time: float  # seconds, exactly as in the file
    values: np.ndarray

    def __post_init__(self) -> None:
        self.values = np.asarray(self.values, dtype=np.float64)
        if self.values.ndim != 2 or self.values.shape[1] != self.skeleton.channel_count:
            raise InvalidMotion(
                f"motion values have shape {self.values.shape}, expected (frames, {self.skeleton.channel_count})"
            )
        if not (self.frame_time > 0 and np.isfinite(self.frame_time)):
            raise InvalidMotion(f"frame time must be a positive number of seconds, got {self.frame_time}")

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])

    @property
    def fps(self) -> float:
        """Frames per second; snapped to the nearest integer when within 0.01 % (files print 1/60 as 0.016667)."""
        rate = 1.0 / self.frame_time
        nearest = round(rate)
        return float(nearest) if nearest > 0 and abs(rate - nearest) <= 1e-4 * nearest else rate

    @property
    def duration(self) -> float:
        return self.n_frames * self.frame_time

    def joint_values(self, joint: int | str) -> np.ndarray:
        """(frames, n_channels) view of one joint's channels."""
        index = self.skeleton.index(joint) if isinstance(joint, str) else joint
        return self.values[:, self.skeleton.channel_slice(index)]


# ----------------------------------------------------------------------------------------------- reading


def read_bvh(source: str | Path | bytes) -> Motion:
    """Read a BVH file from a path, its bytes, or its text (a ``str`` with a line break is text, not a path)."""
    if isinstance(source, bytes):
        return _parse(source)
    if isinstance(source, str) and "\n" in source:
        return parse_bvh(source)
    try:
        data = Path(source).read_bytes()
    except OSError as exc:
        raise InvalidMotion(f"cannot read BVH file {source}: {exc.strerror or exc}") from exc
    try:
        return _parse(data)
    except InvalidMotion as exc:  # a corpus has many files: say which one
        raise InvalidMotion(f"{source}: {exc.detail}", **exc.extra) from exc


def parse_bvh(text: str) -> Motion:
    """Parse BVH text; every error names the line it is on."""
    return _parse(text.encode("utf-8"))


def _decode(data: bytes) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # some exporters write joint names in a legacy code page


def _normalised(raw: bytes) -> bytes:
    """UTF-8 bytes with LF or CRLF line ends, whatever the writing tool used.

    UTF-16 with a byte-order mark (Windows tools' "Unicode"), old Mac CR-only line ends, and the DOS end-of-file
    mark (Ctrl-Z) or NUL padding after the last line are all seen in the wild.
    """
    if raw[:2] in (b"\xff\xfe", b"\xfe\xff"):
        try:
            raw = raw.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError as exc:
            raise InvalidMotion(f"the file starts with a UTF-16 byte-order mark but is not UTF-16 text: {exc}") from None
    raw = raw.rstrip(b"\x00\x1a")
    if b"\r" in raw and b"\n" not in raw:
        raw = raw.replace(b"\r", b"\n")
    return raw


def _parse(raw: bytes) -> Motion:
    """Header by a small Python parser on decoded text; the data block straight from the bytes by numpy."""
    raw = _normalised(raw)
    motion = _MOTION_BYTES.search(raw)
    if motion is None:
        raise InvalidMotion("the file has no MOTION line: is it a BVH file?")
    # 'Frames:' and 'Frame Time:' follow MOTION directly: look only a little way on, never through the data.
    window = raw[motion.end() : motion.end() + 4096]
    frame_time_line = _FRAME_TIME_BYTES.search(window)
    header_end = motion.end() + (frame_time_line.end() if frame_time_line else len(window))
    header = _decode(raw[:header_end])
    skeleton, n_frames, frame_time = _parse_header(header, frame_time_line is not None)
    first_line = header.count("\n") + 2  # the line after 'Frame Time:'; blank lines before data are skipped
    stream = io.BytesIO(raw)  # shares raw's buffer (no copy) until written to
    stream.seek(header_end)
    values = _parse_frames(stream, raw, header_end, skeleton, n_frames, first_line)
    return Motion(skeleton=skeleton, frame_time=frame_time, values=values)


# 'Frame Time:' bounds: 1 FPS (keyframed animation) to 10,000 FPS (far past any capture system). Outside them a
# file is broken or in other units, and resampling it to the model's rate would make millions of frames.
MIN_FRAME_TIME, MAX_FRAME_TIME = 1e-4, 1.0


def _parse_header(text: str, has_frame_time: bool) -> tuple[Skeleton, int, float]:
    """Skeleton, 'Frames:' and 'Frame Time:' from the text up to the end of the 'Frame Time:' line."""
    motion = _MOTION.search(text)
    assert motion is not None  # found in the bytes already
    skeleton = _parse_hierarchy(text[: motion.start()])
    line_of = _line_counter(text)
    frames_match = _FRAMES.search(text, motion.end())
    time_match = _FRAME_TIME.search(text, motion.end())
    if not has_frame_time or frames_match is None or time_match is None or time_match.start() < frames_match.end():
        raise InvalidMotion(f"line {line_of(motion.end()) + 1}: expected 'Frames: N' then 'Frame Time: T' after MOTION")
    between = text[motion.end() : frames_match.start()] + text[frames_match.end() : time_match.start()]
    if between.strip():
        raise InvalidMotion(f"line {line_of(motion.end()) + 1}: unexpected text between MOTION and 'Frame Time:'")
    try:
        n_frames = int(frames_match.group(1))
        if n_frames < 0:
            raise ValueError
    except ValueError:
        raise InvalidMotion(
            f"line {line_of(frames_match.start())}: 'Frames:' must be a whole number, got {frames_match.group(1)!r}"
        ) from None
    try:
        frame_time = float(time_match.group(1))
    except ValueError:
        frame_time = float("nan")
    if not (frame_time > 0 and np.isfinite(frame_time)):
        raise InvalidMotion(
            f"line {line_of(time_match.start())}: 'Frame Time:' must be a positive number of seconds, "
            f"got {time_match.group(1)!r}{_comma_hint(time_match.group(1))}"
        )
    if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
        hint = ("it looks like milliseconds: write seconds, e.g. 0.0333333 for 30 FPS" if 1 < frame_time <= 1000
                else f"motion is captured at 1 to {1 / MIN_FRAME_TIME:.0f} frames a second")
        raise InvalidMotion(f"line {line_of(time_match.start())}: 'Frame Time: {time_match.group(1)[:30]}' is "
                            f"{frame_time:.4g} s a frame; {hint}.")
    return skeleton, n_frames, frame_time


def _line_counter(text: str):  # noqa: ANN202 - small closure
    """1-based line number of a character position (only used for the few positions we report)."""
    return lambda pos: text.count("\n", 0, pos) + 1


def _parse_frames(
    stream: io.BytesIO, raw: bytes, start: int, skeleton: Skeleton, n_frames: int, first_line: int
) -> np.ndarray:
    """Parse the data lines with numpy's C parser; on any problem, find the offending line for the message."""
    n_channels = skeleton.channel_count
    if _NON_SPACE.search(raw, start) is None:  # stops at the first number, so no scan of the data
        values = np.zeros((0, n_channels))
    else:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data" is handled below
                values = np.loadtxt(stream, dtype=np.float64, comments=None, ndmin=2, encoding="latin-1")
        except ValueError as exc:
            _raise_bad_line(raw, start, skeleton, first_line, exc)
        if n_channels == 0 or values.shape[1] != n_channels:
            _raise_bad_line(raw, start, skeleton, first_line, None)
    if values.shape[0] != n_frames:
        raise InvalidMotion(
            f"'Frames:' says {n_frames} but the file has {values.shape[0]} frame lines "
            f"starting at line {first_line}: fix the count or the data (truncated file?)"
        )
    if not np.isfinite(values).all():
        row, column = (int(k[0]) for k in np.nonzero(~np.isfinite(values)))
        number = _data_line_numbers(raw, start, first_line)[row]
        raise InvalidMotion(
            f"line {number}: {_channel_label(skeleton, column)} is {values[row, column]} (value {column + 1} of frame "
            f"{row}), a non-finite value; a BVH needs finite numbers: re-export the motion without undefined values"
        )
    return values


def _channel_label(skeleton: Skeleton, column: int) -> str:
    """ "Spine Xrotation" for a column of ``Motion.values``."""
    joint = int(np.searchsorted(skeleton._starts, column, side="right")) - 1
    j = skeleton.joints[joint]
    return f"{j.name} {j.channels[column - int(skeleton._starts[joint])]}"


def _data_lines(raw: bytes, start: int, first_line: int) -> list[tuple[int, str]]:
    """(line number, text) of each non-blank data line (slow path, errors only)."""
    lines = raw[start:].decode("latin-1").split("\n")[1:]  # [0] is the rest of the 'Frame Time:' line
    return [(number, line) for number, line in enumerate(lines, start=first_line) if line.strip()]


def _data_line_numbers(raw: bytes, start: int, first_line: int) -> list[int]:
    return [number for number, _ in _data_lines(raw, start, first_line)]


# How Windows C runtimes print undefined values: "1.#QNAN", "-1.#IND", "1.#INF", "1.#SNAN" (before VS 2015)
# and "-nan(ind)", "nan(snan)" (since); numpy reads plain "nan" and "inf", refused after parsing instead.
_MSVC_SPECIAL = re.compile(r"^[+-]?(?:\d*\.?\d*#(?P<kind>[A-Za-z]+)\d*|(?P<word>nan|inf)\(\w*\))$", re.IGNORECASE)


def _comma_hint(text: str) -> str:
    """A hint for numbers written with a decimal comma (tools running under a European locale)."""
    return " (decimal commas? BVH numbers use a point: 1.5, not 1,5)" if re.search(r"\d,\d", text) else ""


def _raise_bad_line(raw: bytes, start: int, skeleton: Skeleton, first_line: int, exc: Exception | None) -> None:
    """Slow path, errors only: walk the lines to say which one is wrong and how."""
    n_channels = skeleton.channel_count
    for number, line in _data_lines(raw, start, first_line):
        tokens = line.split()
        if len(tokens) != n_channels:
            raise InvalidMotion(
                f"line {number}: {len(tokens)} values but the hierarchy declares {n_channels} channels"
            ) from exc
        for column, token in enumerate(tokens):
            try:
                float(token)
            except ValueError:
                special = _MSVC_SPECIAL.match(token)
                what = ""
                if special:
                    kind = "an infinity" if (special["kind"] or special["word"]).upper().startswith("INF") else "a NaN"
                    what = f" ({kind} as the Windows C runtime prints it: the exporter wrote an undefined value)"
                raise InvalidMotion(
                    f"line {number}: {token!r} is not a number{what or _comma_hint(token)}; it is "
                    f"{_channel_label(skeleton, column)}, value {column + 1} of the line"
                ) from exc
    raise InvalidMotion(f"the motion data starting at line {first_line} could not be parsed: {exc}") from exc


def _parse_hierarchy(header: str) -> Skeleton:
    """Recursive-descent parse of the (small) HIERARCHY block, with line numbers for errors."""
    tokens: list[tuple[str, int]] = [
        (tok, number) for number, line in enumerate(header.splitlines(), start=1) for tok in line.split()
    ]
    if not tokens or tokens[0][0].upper() != "HIERARCHY":
        raise InvalidMotion("line 1: a BVH file must start with HIERARCHY")
    joints: list[Joint] = []
    pos = 1

    def expect(word: str) -> int:
        nonlocal pos
        if pos >= len(tokens):
            raise InvalidMotion(f"unexpected end of HIERARCHY: expected {word!r} (unbalanced braces?)")
        tok, number = tokens[pos]
        if tok.upper() != word.upper():
            raise InvalidMotion(f"line {number}: expected {word!r}, found {tok!r}")
        pos += 1
        return number

    def numbers(count: int, what: str) -> np.ndarray:
        nonlocal pos
        chunk = tokens[pos : pos + count]
        try:
            if len(chunk) < count:
                raise ValueError
            out = np.array([float(t) for t, _ in chunk])
        except ValueError:
            number = chunk[0][1] if chunk else tokens[-1][1]
            hint = _comma_hint(" ".join(t for t, _ in chunk))
            raise InvalidMotion(f"line {number}: {what} needs {count} numbers{hint}") from None
        if not np.isfinite(out).all():
            raise InvalidMotion(f"line {chunk[0][1]}: {what} is {' '.join(t for t, _ in chunk)}; it needs finite numbers")
        pos += count
        return out

    def name_on_line() -> str:
        # Names run to the end of their line (a few exporters allow spaces) or to a '{' on the same line.
        nonlocal pos
        number = tokens[pos - 1][1]
        parts: list[str] = []
        while pos < len(tokens) and tokens[pos][1] == number and tokens[pos][0] != "{":
            parts.append(tokens[pos][0])
            pos += 1
        if not parts:
            raise InvalidMotion(f"line {number}: joint without a name")
        return " ".join(parts)

    def joint(parent: int, depth: int) -> None:
        nonlocal pos
        if depth > MAX_DEPTH:
            raise InvalidMotion(f"line {tokens[pos - 1][1]}: the hierarchy is more than {MAX_DEPTH} joints deep")
        name = name_on_line()
        expect("{")
        expect("OFFSET")
        offset = numbers(3, "OFFSET")
        channels: tuple[str, ...] = ()
        if pos < len(tokens) and tokens[pos][0].upper() == "CHANNELS":
            number = tokens[pos][1]
            pos += 1
            count_tok = tokens[pos][0] if pos < len(tokens) else ""
            if not (count_tok.isascii() and count_tok.isdigit()):  # "³" is a digit to str.isdigit, not to int()
                raise InvalidMotion(f"line {number}: CHANNELS must be followed by a count, found {count_tok!r}")
            pos += 1
            names = [t for t, _ in tokens[pos : pos + int(count_tok)]]
            canonical = [_CANONICAL.get(n.lower()) for n in names]
            if len(names) < int(count_tok) or None in canonical:
                raise InvalidMotion(
                    f"line {number}: CHANNELS {count_tok} must list {count_tok} of {', '.join(CHANNEL_NAMES)}; "
                    f"got {' '.join(names)}"
                )
            if len(set(canonical)) != len(canonical):
                raise InvalidMotion(f"line {number}: joint {name!r} lists a channel twice")
            channels = tuple(c for c in canonical if c is not None)
            pos += len(names)
        index = len(joints)
        if name in {j.name for j in joints}:
            raise InvalidMotion(f"line {tokens[pos - 1][1]}: joint name {name!r} is used twice")
        joints.append(Joint(name=name, parent=parent, offset=offset, channels=channels))
        while pos < len(tokens) and tokens[pos][0] != "}":
            tok, number = tokens[pos]
            pos += 1
            if tok.upper() == "JOINT":
                joint(index, depth + 1)
            elif tok.upper() == "END":
                if pos < len(tokens) and tokens[pos][0].upper() == "SITE":
                    pos += 1
                expect("{")
                expect("OFFSET")
                joints[index].end_site = numbers(3, "End Site OFFSET")
                expect("}")
            else:
                raise InvalidMotion(f"line {number}: expected JOINT, End Site or '}}', found {tok!r}")
        expect("}")

    expect("ROOT")
    joint(-1, 0)
    if pos < len(tokens):
        tok, number = tokens[pos]
        if tok.upper() == "ROOT":
            raise InvalidMotion(f"line {number}: a second ROOT; one skeleton per file is supported: export the "
                                "character alone, without props or other characters")
        raise InvalidMotion(f"line {number}: unexpected {tok!r} after the root joint's closing brace")
    return Skeleton(joints)


# ----------------------------------------------------------------------------------------------- writing


def write_bvh(motion: Motion, *, decimals: int | None = 6) -> str:
    """BVH text in the standard layout; ``decimals=None`` prints every value exactly (shortest round-trip)."""
    lines = ["HIERARCHY"]
    names = _bvh_names(motion.skeleton)
    children: dict[int, list[int]] = {}
    for i, j in enumerate(motion.skeleton.joints):
        children.setdefault(j.parent, []).append(i)

    def emit(index: int, depth: int) -> None:
        j = motion.skeleton.joints[index]
        tab = "\t" * depth
        lines.append(f"{tab}{'ROOT' if j.parent < 0 else 'JOINT'} {names[index]}")
        lines.append(f"{tab}{{")
        lines.append(f"{tab}\tOFFSET {_vec(j.offset, decimals)}")
        # Always a CHANNELS line, even "CHANNELS 0": three.js BVHLoader expects one after every OFFSET.
        lines.append(f"{tab}\tCHANNELS {len(j.channels)}{''.join(' ' + c for c in j.channels)}")
        for child in children.get(index, []):
            emit(child, depth + 1)
        if j.end_site is not None:
            end = _vec(j.end_site, decimals)
            lines.extend([f"{tab}\tEnd Site", f"{tab}\t{{", f"{tab}\t\tOFFSET {end}", f"{tab}\t}}"])
        lines.append(f"{tab}}}")

    for root in children.get(-1, []):
        emit(root, 0)
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {_frame_time(motion.frame_time)}"]
    return "\n".join(lines) + "\n" + _format_frames(motion.values, decimals)


def _bvh_names(skeleton: Skeleton) -> list[str]:
    """Joint names as one token each: runs of blanks become "_" (the reader would keep "Bip01 L Thigh", but
    three.js BVHLoader, bvh-python and PyMO take only the first word, renaming and merging such bones)."""
    names = [_BLANKS.sub("_", j.name.strip()) for j in skeleton.joints]
    seen: dict[str, str] = {}
    for original, name in zip(skeleton.names, names):
        if not name or "{" in name or "}" in name:
            raise InvalidMotion(f"cannot write a BVH joint named {original!r}: give the joint a name without braces")
        if name.upper() in ("END", "SITE"):
            raise InvalidMotion(f"cannot write a BVH joint named {original!r}: other BVH readers take it for an "
                                "End Site; rename the joint")
        if name in seen:
            raise InvalidMotion(
                f"cannot write joints {seen[name]!r} and {original!r}: both are written as {name!r} "
                "(blanks in BVH names become '_'); rename one of them"
            )
        seen[name] = original
    return names


def _frame_time(seconds: float) -> str:
    """The usual six decimals ("0.050000") when they are exact, else repr(): the shortest exact text."""
    six = f"{float(seconds):.6f}"
    return six if float(six) == float(seconds) else repr(float(seconds))


def _vec(v: np.ndarray, decimals: int | None) -> str:
    return " ".join(repr(float(x)) if decimals is None else f"{float(x) + 0.0:.{decimals}f}" for x in v)


def _format_frames(values: np.ndarray, decimals: int | None) -> str:
    """One line per frame, formatted in blocks by one C-level ``%`` per block (no per-value Python loop).

    (A numpy digit-scatter formatter was tried: no faster than this on these machines, so not kept.)
    """
    n_frames, n_channels = values.shape
    if n_frames == 0:
        return ""
    if not np.isfinite(values).all():
        raise InvalidMotion("cannot write a BVH with non-finite values (nan or inf)")
    fmt = "%r" if decimals is None else f"%.{int(decimals)}f"
    values = values + 0.0  # turn -0.0 into 0.0 so files do not fill with "-0.000000"
    # Channels that never change (undriven joints keep the template's values) are written into the line
    # template once, so only the moving channels are formatted per frame.
    constant = (values == values[:1]).all(axis=0)
    fields = [(fmt % float(values[0, c])).replace("%", "%%") if constant[c] else fmt for c in range(n_channels)]
    line = " ".join(fields) + "\n"
    moving = values[:, ~constant]
    per_line = max(1, moving.shape[1])
    block = max(1, 200_000 // per_line)
    parts = []
    for start in range(0, n_frames, block):
        chunk = moving[start : start + block]
        parts.append((line * len(chunk)) % tuple(chunk.ravel().tolist()))
    return "".join(parts)
