"""The bytes of a WAV upload before libsndfile sees them: what it is, whether it is whole, and light repairs.

libsndfile is strict where writers are sloppy and lenient where uploads are broken: it refuses a file whose
writer forgot a pad byte or put 'data' before 'fmt ', and silently shortens a file cut off in transit. So
the RIFF chunks are walked here first: a cut-off file is refused, the placeholder lengths that streaming
writers leave (ffmpeg 0xFFFFFFFF, sox and arecord 0x7FFFF000, others 0) mean "to the end of the file", and a
file with a recoverable layout is rewritten as a canonical fmt + data WAV that libsndfile reads as meant.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

from app.errors import InvalidAudio

# Streaming writers cannot seek back to write the length: ffmpeg leaves 0xFFFFFFFF, sox and arecord a
# length just under 2 GiB (0x7FFFF000), some recorders 0. Any such length larger than the upload is one.
_PLACEHOLDER_MIN = 0x7FFF0000
_STREAMED = 0xFFFFFFFF


@dataclass(frozen=True)
class _Span:
    """A chunk body: where it starts in the file and how many bytes of it to use."""

    start: int
    size: int


# (signature test, what it looks like, extension for the ffmpeg hint)
_SIGNATURES: tuple[tuple[Callable[[bytes], bool], str, str], ...] = (
    (lambda b: b.startswith(b"NIST_1A"), "NIST SPHERE (TIMIT and other LDC corpora)", "sph"),
    (lambda b: b.startswith(b"riff\x2e\x91\xcf\x11"), "Sony Wave64", "w64"),
    (lambda b: b.startswith(b"ID3") or (len(b) > 1 and b[0] == 0xFF and b[1] & 0xF6 in (0xF2, 0xF4, 0xF6)), "MP3", "mp3"),
    (lambda b: len(b) > 1 and b[0] == 0xFF and b[1] & 0xF6 == 0xF0, "AAC", "aac"),
    (lambda b: b.startswith(b"fLaC"), "FLAC", "flac"),
    (lambda b: b.startswith(b"OggS"), "Ogg (Vorbis or Opus)", "ogg"),
    (lambda b: b[4:8] == b"ftyp", "MP4/M4A", "m4a"),
    (lambda b: b.startswith(b"\x1a\x45\xdf\xa3"), "WebM/Matroska", "webm"),
    (lambda b: b.startswith(b"FORM") and b[8:12] in (b"AIFF", b"AIFC"), "AIFF", "aiff"),
    (lambda b: b.startswith(b".snd"), "Sun AU", "au"),
    (lambda b: b.startswith(b"caff"), "CAF", "caf"),
    (lambda b: b.startswith(b"#!AMR"), "AMR", "amr"),
    (lambda b: b.startswith(b"RIFF") and b[8:12] != b"WAVE", "a RIFF file that is not WAVE (e.g. AVI or WebP)", "avi"),
)


_RIFF_IDS = (b"RIFF", b"RIFX", b"RF64", b"BW64")  # BW64: EBU's RF64 (ITU-R BS.2088), which libsndfile does not know


# WAVE format tags libsndfile may decode here: PCM, IEEE float, A-law, µ-law, and "extensible", whose
# SubFormat GUID starts with one of the others. Any other codec is refused from the header, before libsndfile
# opens it: its MPEG decoder reads ahead at open (and writes to stderr), and the ADPCM and GSM decoders are where
# its memory-safety bugs have been. Names as libsndfile gives them, for the common ones.
_ACCEPTED_TAGS = frozenset({0x0001, 0x0003, 0x0006, 0x0007})
_EXTENSIBLE = 0xFFFE
_COMPANDED = frozenset({0x0006, 0x0007})  # A-law, µ-law: one byte a sample
_TAG_NAMES = {0x0002: "MS_ADPCM", 0x0011: "IMA_ADPCM", 0x0031: "GSM610", 0x0040: "G721_32", 0x0045: "G723_24",
              0x0050: "MPEG_LAYER_II", 0x0055: "MPEG_LAYER_III", 0x0161: "WMA", 0x2000: "AC3", 0x674F: "VORBIS"}


def _codec_tag(blob: bytes, fmt: _Span, endian: str) -> int:
    """The codec of a fmt chunk: its format tag, or for WAVE_FORMAT_EXTENSIBLE the tag its SubFormat GUID holds."""
    (tag,) = struct.unpack_from(endian + "H", blob, fmt.start)
    if tag == _EXTENSIBLE and fmt.size >= 40:
        (tag,) = struct.unpack_from(endian + "H", blob, fmt.start + 24)
    return int(tag)


def check_magic(blob: bytes) -> None:
    """Reject anything that is not RIFF/RIFX/RF64/BW64 + WAVE, naming what it looks like instead."""
    if not blob:
        raise InvalidAudio("The upload is empty; send a WAV file with the speech.", reason="empty")
    if blob[:4] in _RIFF_IDS and blob[8:12] == b"WAVE":
        return
    if len(blob) < 12 and blob[:4] in _RIFF_IDS:
        raise InvalidAudio(
            f"The WAV file is truncated ({len(blob)} bytes, shorter than a WAV header); upload the complete file.",
            reason="truncated",
        )
    start = _printable(blob[:4])
    if blob[:2] in (b"\xff\xfe", b"\xfe\xff"):  # before the MP3 test: FF FE also looks like an MP3 frame sync
        raise InvalidAudio(
            "The upload is UTF-16 text, not a WAV file (Praat saves TextGrids so: a transcript belongs in the "
            "transcript field); send the speech as a WAV file.", reason="not-wav", detected="text")
    for test, kind, ext in _SIGNATURES:
        if test(blob):
            raise InvalidAudio(
                f"The upload is not a WAV file (it starts with '{start}', which looks like {kind}); "
                f"convert it to WAV, e.g. `ffmpeg -i in.{ext} out.wav`.",
                reason="not-wav",
                detected=kind,
            )
    head = blob[:512]
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as exc:  # text whose 512th byte is inside a character is still text
        text = head[: exc.start].decode("utf-8") if exc.start > len(head) - 4 and len(blob) > len(head) else ""
    text = text.removeprefix("\ufeff").rstrip("\x00")  # a UTF-8 mark before text; silence in raw PCM is NUL bytes
    if text.lstrip().startswith(("UklGR", "data:audio/", "data:application/octet-stream;base64,")):
        raise InvalidAudio(
            "The upload is a WAV file encoded as base64 text (as a data: URL from FileReader.readAsDataURL, or a "
            "part sent with Content-Transfer-Encoding: base64); send the file's bytes themselves (curl -F "
            "audio=@speech.wav; in a browser, FormData.append('audio', file)).",
            reason="not-wav",
            detected="base64",
        )
    if text and all(ch.isprintable() or ch.isspace() for ch in text):
        hint = " (a transcript belongs in the transcript field)" if text.lstrip()[:1] in ("{", "[") else ""
        raise InvalidAudio(
            f"The upload is text, not a WAV file (it starts with '{start}'){hint}; "
            f"send the speech as a WAV file, e.g. `ffmpeg -i in.mp3 out.wav`.",
            reason="not-wav",
            detected="text",
        )
    raise InvalidAudio(
        f"The upload is not a WAV file (it starts with '{start}', not 'RIFF…WAVE'); "
        f"convert it to WAV, e.g. `ffmpeg -i in.mp3 out.wav`, or, for raw PCM samples without a header, "
        f"`sox -t raw -r 16000 -e signed -b 16 -c 1 in.raw out.wav` with the rate and format they have.",
        reason="not-wav",
    )


def _printable(head: bytes) -> str:
    return "".join(chr(c) if 32 <= c < 127 else f"\\x{c:02x}" for c in head)


_KNOWN_IDS = frozenset({b"fmt ", b"data", b"LIST", b"fact", b"cue ", b"bext", b"JUNK", b"junk", b"id3 ", b"ID3 ",
                        b"smpl", b"inst", b"PEAK", b"iXML", b"_PMX", b"acid", b"plst", b"labl", b"note", b"FLLR"})


def _is_chunk_id(cid: bytes) -> bool:
    """Four printable ASCII bytes, as every RIFF chunk id is ('fmt ', 'LIST', 'id3 ', ...)."""
    return len(cid) == 4 and all(32 <= c < 127 for c in cid) and cid != b"    "


def _chunk_follows(blob: bytes, offset: int, endian: str) -> bool:
    """True if a plausible chunk header (id and a size that fits) starts at ``offset``."""
    if offset + 8 > len(blob) or not _is_chunk_id(blob[offset : offset + 4]):
        return False
    (size,) = struct.unpack_from(endian + "I", blob, offset + 4)
    return offset + 8 + size <= len(blob)


# Chunks a streaming writer may append after samples of unknown length (ffmpeg's id3 tag, a recorder's LIST
# or bext); looked for in the last 256 KiB only (a tag with cover art past that is read as samples, as before:
# scanning costs about 3.5 ms here).
_TRAILING_IDS = sorted(_KNOWN_IDS - {b"fmt ", b"data"})
_TRAILING_SPAN = 256 << 10
_TRAILING_CHUNKS = 16  # ffmpeg appends one; a recorder's LIST, bext, iXML and cue make a few


def _samples_end(blob: bytes, body: int, fmt: _Span, endian: str) -> int:
    """Where the samples of a streamed 'data' chunk (length unknown) end: at the first chunk of _TRAILING_IDS
    that starts on a whole sample frame and from which chunk after chunk ends exactly at the end of the file;
    else at the end of the file. Samples that happen to spell an id and a fitting size are not that exact."""
    block = max(_block_align(blob, fmt, endian), 1)
    starts: list[int] = []  # bytes.find per id: memchr-fast, where one regex of all ids is 5x slower
    for cid in _TRAILING_IDS:
        at = blob.find(cid, max(body, len(blob) - _TRAILING_SPAN))
        while at != -1 and len(starts) < MAX_CHUNKS:
            starts.append(at)
            at = blob.find(cid, at + 1)
    failed: set[int] = set()  # offsets whose chain of chunks does not end at the end of the file
    for start in sorted(starts):
        length = start - body
        # Whole frames of an odd byte count and the pad byte after them (with 1-byte frames, a zero byte there:
        # 8-bit silence is 128), else whole frames.
        if length % 2 == 0 and (length - 1) % block == 0 and (length % block or blob[start - 1] == 0):
            samples: int | None = length - 1
        else:
            samples = length if length % block == 0 else None
        if samples is not None and start not in failed and _tiles_to_end(blob, start, endian, failed):
            return body + samples
    return len(blob)


def _tiles_to_end(blob: bytes, offset: int, endian: str, failed: set[int]) -> bool:
    """Chunks from ``offset`` on (each padded to even length; the last pad may be missing) end at the file's end.
    Offsets walked in vain join ``failed``, so no chunk is walked twice however many candidates share it."""
    walked: list[int] = []
    while (offset + 8 <= len(blob) and offset not in failed and len(walked) < _TRAILING_CHUNKS
           and _is_chunk_id(blob[offset : offset + 4])):
        walked.append(offset)
        (size,) = struct.unpack_from(endian + "I", blob, offset + 4)
        end = offset + 8 + size
        if end == len(blob) or (size & 1 and end + 1 == len(blob)):
            return True
        offset = end + (size & 1)
    failed.update(walked)
    return False


def _truncated_header(blob: bytes) -> InvalidAudio:
    return InvalidAudio(
        f"The WAV file is truncated: it ends inside its header, before the samples ({len(blob)} bytes); "
        "upload the complete file.",
        reason="truncated",
        present_bytes=len(blob),
    )


MAX_CHUNKS = 1000  # a DAW's WAV holds a dozen or two (fmt, data, LIST, bext, iXML, cue, smpl, PEAK, JUNK...)


def normalise_wav(blob: bytes, *, canonical: bool = False) -> bytes:
    """Walk the chunks of a RIFF/RIFX/RF64/BW64 WAVE file: refuse a cut-off one, rewrite a recoverable layout.

    Returns ``blob`` itself when libsndfile reads it as it is, else (or always, with ``canonical``: for a file
    whose metadata chunks libsndfile chokes on) a minimal ``fmt `` + ``data`` WAV of the same samples.
    """
    endian = ">" if blob[:4] == b"RIFX" else "<"
    fmt: _Span | None = None
    data: _Span | None = None
    ds64_data: int | None = None
    rewrite, streamed, cut = canonical or blob[:4] == b"BW64", False, False
    previous_odd = False
    offset, chunks = 12, 0
    while offset + 8 <= len(blob):
        chunks += 1
        if chunks > MAX_CHUNKS:  # each costs a Python step here and again in libsndfile: 6 M empty ones, 12 s
            raise InvalidAudio(
                f"The WAV holds over {MAX_CHUNKS} chunks; real files hold a few (fmt, data, LIST, bext, cue...). "
                "Re-export it, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                reason="unreadable-header",
            )
        cid = blob[offset : offset + 4]
        # A writer that forgot the pad byte after an odd-sized chunk: the next id starts one byte earlier. What
        # is read here is then the id's last three letters and a size byte, which may itself be printable
        # ("ataB"), so a well-known id one byte earlier also counts.
        earlier = blob[offset - 1 : offset + 3]
        if previous_odd and _is_chunk_id(earlier) and (not _is_chunk_id(cid) or (earlier in _KNOWN_IDS
                                                                                 and cid not in _KNOWN_IDS)):
            offset, previous_odd, rewrite = offset - 1, False, True
            continue
        if not _is_chunk_id(cid):
            break  # bytes after the last chunk that are not a chunk (junk, zeros): ignored
        (size,) = struct.unpack_from(endian + "I", blob, offset + 4)
        body = offset + 8
        if cid == b"ds64" and body + 16 <= len(blob):
            (ds64_data,) = struct.unpack_from("<Q", blob, body + 8)  # RF64: the real 64-bit data size
        elif cid == b"fmt ":
            if body + size > len(blob):
                raise _truncated_header(blob)
            if size < 14:
                raise InvalidAudio(
                    f"The WAV 'fmt ' chunk is {size} bytes, too short to describe the audio; re-export the file, "
                    "e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unreadable-header",
                )
            channels, rate = struct.unpack_from(endian + "HI", blob, body + 2)
            if channels == 0 or not 1 <= rate <= 10_000_000:  # libsndfile would only say "SF_INFO incomplete"
                raise InvalidAudio(
                    f"The WAV header gives {channels} channels at {rate} Hz, which no recording has: the header is "
                    "damaged; re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unreadable-header",
                )
            if fmt is not None:  # a second description of the samples: which one holds is anyone's guess
                if blob[fmt.start : fmt.start + fmt.size] != blob[body : body + size]:
                    raise InvalidAudio(
                        "The WAV holds two 'fmt ' chunks that describe the samples differently, so its rate and "
                        "length are unknown; re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                        reason="unreadable-header",
                    )
                rewrite = True  # the same twice: libsndfile would read the second; keep one
            fmt = _Span(body, size)
            tag = _codec_tag(blob, fmt, endian)
            (bits,) = struct.unpack_from(endian + "H", blob, body + 14) if size >= 16 else (8,)
            if tag in _COMPANDED and bits != 8:  # libsndfile reads a byte a sample whatever the header says
                raise InvalidAudio(
                    f"The WAV header says {'A-law' if tag == 0x0006 else 'µ-law'} at {bits} bits a sample, but "
                    "A-law and µ-law samples are 8 bits: the header is inconsistent, and the length read from it "
                    "would be wrong. Re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unreadable-header",
                )
            if tag == 0x0001 and bits > 32:  # scipy.io.wavfile writes int64 as it is; libsndfile has no such codec
                raise InvalidAudio(
                    f"The WAV holds {bits}-bit integer samples; PCM WAVs are read at 8 to 32 bits. Convert it, e.g. "
                    "`ffmpeg -i in.wav -c:a pcm_s16le out.wav`, or write it from numpy as int16, int32 or float32.",
                    reason="unsupported-codec",
                    subtype=f"PCM_{bits}",
                )
            if tag == 0x0003 and bits not in (32, 64):  # libsndfile would only say "Unspecified internal error"
                raise InvalidAudio(
                    f"The WAV header says float samples of {bits} bits, but float WAVs hold 32- or 64-bit samples: "
                    "the header is inconsistent. Re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unreadable-header",
                )
            if tag not in _ACCEPTED_TAGS | {_EXTENSIBLE}:
                name = _TAG_NAMES.get(tag, f"0x{tag:04X}")
                raise InvalidAudio(
                    f"The WAV codec {name if tag in _TAG_NAMES else 'with format tag ' + name} is not supported (use PCM 8/16/24/32-bit, 32/64-bit float, µ-law or "
                    "A-law); convert it to 16-bit PCM WAV, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unsupported-codec",
                    subtype=name,
                )
        elif cid == b"data":
            present = len(blob) - body
            if size == _STREAMED and ds64_data:
                size = ds64_data
            if size in (0, _STREAMED) or size >= _PLACEHOLDER_MIN:
                unknown = size > present or (size == 0 and present > 0 and not _chunk_follows(blob, body, endian))
                if unknown:  # a streaming writer's placeholder: the samples run to the end of the file
                    if fmt is None:
                        raise _truncated_header(blob)
                    data, streamed = _Span(body, _samples_end(blob, body, fmt, endian) - body), True
                    break
            if data is not None and data.size and size:  # libsndfile reads only the last: the rest would be lost
                raise InvalidAudio(
                    "The WAV holds two 'data' chunks of samples; a WAV has one, and only part of the audio would be "
                    "read. Re-export the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`.",
                    reason="unreadable-header",
                )
            if data is not None:
                rewrite = True  # an empty 'data' beside the one with the samples: keep that one
                if not size:
                    offset = body + size + (size & 1)
                    previous_odd = False
                    continue
            data = _Span(body, size)
            if fmt is None:
                rewrite = True  # 'data' before 'fmt ' (rare writers): libsndfile gives up, so reorder
        if body + size > len(blob) and cid != b"data":
            cut = True
            break
        previous_odd = bool(size & 1)
        offset = body + size + (size & 1)  # chunks are padded to an even length

    if fmt is None or data is None:
        # The file ended inside a chunk, or after the format with no samples: an interrupted upload.
        if cut or (offset + 8 > len(blob) and (offset < len(blob) or fmt is not None)):
            raise _truncated_header(blob)
        if data is not None:  # libsndfile would say "No 'data' chunk marker" of a file that has one
            raise InvalidAudio(
                "The WAV has samples but no 'fmt ' chunk that says what they are (rate, channels, bits); re-export "
                "the file, e.g. `ffmpeg -i in.wav -c:a pcm_s16le out.wav`, or for raw samples "
                "`ffmpeg -f s16le -ar 16000 -ac 1 -i in.raw out.wav`.",
                reason="unreadable-header",
            )
        return blob  # libsndfile names what is missing or wrong
    block = max(_block_align(blob, fmt, endian), 1)
    present = len(blob) - data.start
    # A writer may declare a length that is not whole sample frames; short only by that part is fine.
    if not streamed and present < data.size and (present < data.size - data.size % block or data.size % block == 0):
        raise InvalidAudio(
            f"The WAV file is truncated: its header declares {data.size} bytes of samples but only {present} "
            f"are present; upload the complete file.",
            reason="truncated",
            declared_bytes=data.size,
            present_bytes=present,
        )
    if not (rewrite or streamed):
        return blob
    length = min(data.size, present)
    return _canonical(blob, endian, fmt, _Span(data.start, length - length % block))


def _block_align(blob: bytes, fmt: _Span, endian: str) -> int:
    """Bytes per sample frame (nBlockAlign of the fmt chunk)."""
    (align,) = struct.unpack_from(endian + "H", blob, fmt.start + 12)
    return int(align)


def _canonical(blob: bytes, endian: str, fmt: _Span, data: _Span) -> bytes:
    """A minimal WAV (RIFF, or RIFX for big-endian) with the file's fmt chunk and the given data bytes."""
    fmt_body = blob[fmt.start : fmt.start + fmt.size] + (b"\0" if fmt.size & 1 else b"")
    samples = blob[data.start : data.start + data.size]
    body = (
        b"WAVE"
        + b"fmt " + struct.pack(endian + "I", fmt.size) + fmt_body
        + b"data" + struct.pack(endian + "I", len(samples)) + samples
        + (b"\0" if len(samples) & 1 else b"")
    )
    return (b"RIFX" if endian == ">" else b"RIFF") + struct.pack(endian + "I", len(body)) + body
