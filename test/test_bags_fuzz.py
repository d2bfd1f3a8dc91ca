# SPDX-License-Identifier: Apache-2.0
"""Fuzzing `analyze` and `recover` against a differential oracle (Hypothesis, fresh examples).

The undamaged input is a contract bag of ``N_EP`` episodes cut into many small chunks
(``CHUNK`` bytes: about one message each).  Each example mutates a copy of it (a flipped
byte or a cut anywhere in the MCAP file, a byte of metadata.yaml replaced, messages
dropped, duplicated, swapped, cut short or garbled, custom_data replaced) and knows which
episodes the mutation *touched* (those with a message in the damaged chunk, the cut-off
part, or the edited messages).  The oracle:

* ``analyze`` either exits 2 with an ERROR naming the problem, or exits as the analysis of
  the undamaged bag does with report files (moments.csv, theory.csv, summary.json) equal,
  byte for byte, to those of the undamaged bag restricted to the episodes it kept: every
  episode left out is named in a warning, and every episode the mutation did not touch is
  kept.  Under ``--skip-damaged`` damage in the MCAP file that leaves an episode intact
  must not be answered with exit 2.
* ``recover`` returns every message of every chunk the mutation did not touch, bit for bit
  (topic, log and publish time, CDR bytes, read back with the ``mcap`` library), and
  nothing else (the touched chunk's messages too, all of them, when the flipped byte was
  a length the scan can do without); the recovered custom_data is the recorded one
  unless a warning says the copies differ; a recovery that would hold nothing exits 2
  naming why.

Profiles (``BRAITENBERG_FUZZ_PROFILE``): ``ci`` (default, a few hundred examples over the
module, under a minute on an idle machine) and ``thorough`` (twenty times as many).
Examples are fresh each run, drawn from ``BRAITENBERG_FUZZ_SEED`` (random when unset and
printed with a failing example, so that ``BRAITENBERG_FUZZ_SEED=<seed>`` replays it).
``test_the_oracle_fails_planted_faults`` runs the same properties against a reader that
refuses every bag, one that silently loses an episode and a recovery that returns
nothing, and asserts that each is caught.
"""

from __future__ import annotations

import functools
import json
import logging
import os
import random
import re
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest
from bagkit import Msg, chunk_table, contract_messages, mcap_messages, write_messages
from conftest import CONFIG
from hypothesis import Phase, given, note, seed, settings
from hypothesis import strategies as st

from braitenberg_ros.bags import open_bag
from braitenberg_ros.cli import main as cli_main
from braitenberg_ros.engines import simulate_ensemble
from braitenberg_ros.model import load_scenario

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(1800)]

settings.register_profile("ci", max_examples=100, deadline=None, database=None, print_blob=True)
settings.register_profile(
    "thorough", max_examples=2000, deadline=None, database=None, print_blob=True
)
PROFILE = settings.get_profile(os.environ.get("BRAITENBERG_FUZZ_PROFILE", "ci"))
SEED = int(os.environ.get("BRAITENBERG_FUZZ_SEED") or random.SystemRandom().randrange(2**32))

N_EP = 4
ALL = frozenset(range(N_EP))
CHUNK = 512
SCN = load_scenario(CONFIG / "fig3_moments.yaml", {"duration": 0.05})
BATCH = simulate_ensemble(SCN, N_EP, model="sensor", keep_paths=N_EP, workers=1)
GOOD = contract_messages(SCN, BATCH.paths)
CUSTOM = {"scenario": SCN.to_yaml()}
#: Episode of each message of GOOD (each episode message is followed by its odometry).
EPISODE_OF = [sum(m[0] == "/episode" for m in GOOD[: i + 1]) - 1 for i in range(len(GOOD))]


def fuzz(share: float) -> Callable:
    """Return the settings of one property: ``share`` of the profile's examples, drawn from SEED."""
    n = max(1, round(PROFILE.max_examples * share))
    return lambda f: seed(SEED)(settings(PROFILE, max_examples=n)(f))


# ---------------------------------------------------------------- the undamaged input
@dataclass(frozen=True)
class Chunk:
    """One chunk of the undamaged file: byte range and the episodes of its messages."""

    offset: int
    length: int
    messages: list[Msg]
    episodes: frozenset[int]


@dataclass(frozen=True)
class Base:
    bag: Path
    mcap: bytes
    meta: bytes
    chunks: list[Chunk]


@functools.cache
def base() -> Base:
    root = Path(tempfile.mkdtemp(prefix="fuzz-base-"))
    bag = write_messages(root / "bag", GOOD, custom_data=CUSTOM, chunk_size=CHUNK)
    table, _closing = chunk_table(bag / "bag_0.mcap")
    chunks, i = [], 0
    for off, length, msgs in table:
        assert msgs == [(t, lt, pt, d) for t, d, lt, pt in GOOD[i : i + len(msgs)]]
        chunks.append(Chunk(off, length, msgs, frozenset(EPISODE_OF[i : i + len(msgs)])))
        i += len(msgs)
    assert i == len(GOOD) and len(chunks) >= 20, "a bag of many chunks"
    return Base(
        bag, (bag / "bag_0.mcap").read_bytes(), (bag / "metadata.yaml").read_bytes(), chunks
    )


@pytest.fixture(scope="module", autouse=True)
def built() -> Base:
    """Build the undamaged bag before any example (not while Hypothesis times a draw)."""
    return base()


@contextmanager
def workdir() -> Iterator[Path]:
    """Yield a fresh directory per example (not pytest's tmp_path: it is function-scoped)."""
    d = Path(tempfile.mkdtemp(prefix="fuzz-"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


def copy_with(d: Path, *, mcap: bytes | None = None, meta: bytes | None = None) -> Path:
    b = base()
    bag = d / "bag"
    bag.mkdir()
    (bag / "bag_0.mcap").write_bytes(b.mcap if mcap is None else mcap)
    (bag / "metadata.yaml").write_bytes(b.meta if meta is None else meta)
    return bag


# ---------------------------------------------------------------- the callables under test
@dataclass(frozen=True)
class Outcome:
    """Exit status, log text, and the report files (summary.json made steady)."""

    code: int
    log: str
    files: tuple[tuple[str, str], ...] = ()


class _Capture(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(f"{record.levelname} {record.getMessage()}")


def _cli(argv: list[str]) -> tuple[int, str]:
    cap = _Capture()
    root = logging.getLogger()
    old = root.level
    root.addHandler(cap)
    root.setLevel(min(old, logging.WARNING) or logging.WARNING)
    try:
        code = cli_main(argv)
    finally:
        root.removeHandler(cap)
        root.setLevel(old)
    return code, "\n".join(cap.lines)


def _steady(doc: object) -> object:
    """summary.json without what differs between runs of equal input: paths, wall times.

    ``episodes.left_out`` names what a damaged input lost (the warning says the same, and
    the oracle checks it there); ``episodes.kept`` stays.
    """
    if isinstance(doc, dict):
        return {
            k: _steady(v)
            for k, v in doc.items()
            if k not in ("source", "left_out") and not k.endswith("wall_time_s")
        }
    if isinstance(doc, list):
        return [_steady(v) for v in doc]
    return doc


def report_files(out: Path) -> tuple[tuple[str, str], ...]:
    files = []
    for name in ("moments.csv", "theory.csv", "summary.json"):
        if (out / name).is_file():
            text = (out / name).read_text()
            if name == "summary.json":
                text = json.dumps(_steady(json.loads(text)), sort_keys=True)
            files.append((name, text))
    return tuple(files)


def real_analyze(bag: Path, out: Path, skip: bool) -> Outcome:
    code, text = _cli(
        [
            "analyze",
            str(bag),
            "--out",
            str(out),
            "--no-plots",
            *(["--skip-damaged"] if skip else []),
        ]
    )
    return Outcome(code, text, report_files(out) if code != 2 else ())


def real_recover(bag: Path, out: Path) -> tuple[int, str]:
    return _cli(["recover", str(bag), "--out", str(out)])


Analyze = Callable[[Path, Path, bool], Outcome]
Recover = Callable[[Path, Path], tuple[int, str]]


@functools.cache
def reference(kept: frozenset[int]) -> Outcome:
    """``analyze`` of the undamaged messages of the episodes ``kept`` only."""
    d = Path(tempfile.mkdtemp(prefix="fuzz-ref-"))
    msgs = [m for m, e in zip(GOOD, EPISODE_OF, strict=True) if e in kept]
    bag = write_messages(d / "bag", msgs, custom_data=CUSTOM, chunk_size=CHUNK)
    got = real_analyze(bag, d / "out", False)
    assert got.code != 2 and named_left_out(got.log) <= ALL - kept, got.log
    return got


# ---------------------------------------------------------------- the oracle
_LEFT_OUT = re.compile(
    r"left out \d+ of \d+ episode\(s\): (.*?)(?:$|; no start|; \d+ odom)", re.MULTILINE
)
_NO_START = re.compile(r"no start message for episode\(s\) ([\d, -]+)")


def named_left_out(text: str) -> set[int]:
    """Episodes a warning names as left out (or as having no start message)."""
    out: set[int] = set()
    for m in _LEFT_OUT.finditer(text):
        out |= {
            int(part.split(" ", 1)[0])
            for part in m.group(1).split("; ")
            if part.split(" ", 1)[0].isdigit()
        }
    for m in _NO_START.finditer(text):
        for part in m.group(1).split(","):
            a, _, b = part.strip().partition("-")
            out |= set(range(int(a), int(b or a) + 1))
    return out


def check_analysis(
    got: Outcome, touched: frozenset[int], *, must_accept: bool, present: frozenset[int] = ALL
) -> None:
    """Check an ``analyze`` outcome against the oracle (see the module docstring).

    ``present``: the episodes of which the input still holds a message (one with none
    left cannot be named by the analysis: it never knew of it).
    """
    assert "Traceback" not in got.log
    if got.code == 2:
        assert "ERROR" in got.log and len(got.log.strip()) > 20, got.log
        assert not (must_accept and ALL - touched), (
            f"exit 2 under --skip-damaged, but episodes {sorted(ALL - touched)} are intact:"
            f" {got.log}"
        )
        return
    kept = present - named_left_out(got.log)
    assert ALL - touched <= kept, (
        f"untouched episodes {sorted((ALL - touched) - kept)} were left out: {got.log}"
    )
    want = reference(frozenset(kept))
    assert got.code == want.code, (got.code, want.code, got.log)
    assert got.files == want.files, (
        f"report differs from the undamaged bag's restricted to episodes {sorted(kept)}"
        f"{' (no warning names a left-out episode)' if kept == ALL else ''}: {got.log}"
    )


def check_recovery(
    code: int, text: str, out: Path, want: list[Msg], or_else: list[Msg] | None = None
) -> None:
    """Check a recovery: exactly ``want`` (file order, bit for bit), or exit 2 if empty.

    ``or_else``: also accepted (the undamaged messages, when the mutated bytes may not
    have been data: a chunk's length field the scan can do without).
    """
    assert "Traceback" not in text
    if not want and not or_else:
        assert code == 2 and "nothing recovered" in text, (code, text)
        assert not out.exists()
        return
    assert code == 0, f"recover failed although {len(want)} messages are intact: {text}"
    got = mcap_messages(out)
    assert got == want or got == or_else, (
        f"recovered {len(got)} messages, want {len(want)}"
        f"{'' if or_else is None else f' or {len(or_else)}'}: {text}"
    )
    # ... and the bag's custom_data (its scenario) as recorded, or a warning says otherwise
    custom = open_bag(out).custom_data
    assert custom == {**CUSTOM, "log_time_clock": "system"} or "custom_data" in text, (
        f"recovered custom_data differs silently: {custom}"
    )


def touched_by_flip(at: int) -> tuple[frozenset[int], int | None]:
    """(episodes touched, index of the chunk) of a byte flipped at offset ``at``."""
    for j, c in enumerate(base().chunks):
        if c.offset <= at < c.offset + c.length:
            return c.episodes, j
    return frozenset(), None


# ---------------------------------------------------------------- the properties
def prop_flip(
    at: int, mask: int, skip: bool, analyze: Analyze = real_analyze, recover: Recover = real_recover
) -> None:
    """Flip one byte of the MCAP file: only the chunk holding it (if any) is lost."""
    touched, k = touched_by_flip(at)
    note(f"BRAITENBERG_FUZZ_SEED={SEED}; flip {mask:#04x} at {at} (chunk {k}), skip {skip}")
    data = bytearray(base().mcap)
    data[at] ^= mask
    with workdir() as d:
        bag = copy_with(d, mcap=bytes(data))
        present = frozenset().union(*(c.episodes for j, c in enumerate(base().chunks) if j != k))
        check_analysis(analyze(bag, d / "out", skip), touched, must_accept=skip, present=present)
        want = [m for j, c in enumerate(base().chunks) if j != k for m in c.messages]
        everything = [m for c in base().chunks for m in c.messages]
        check_recovery(*recover(bag, d / "rec"), d / "rec", want, everything)


def prop_cut(keep: int, analyze: Analyze = real_analyze, recover: Recover = real_recover) -> None:
    """Cut the MCAP file after ``keep`` bytes: every complete chunk before the cut is kept."""
    note(f"BRAITENBERG_FUZZ_SEED={SEED}; cut at {keep} of {len(base().mcap)} bytes")
    whole = [c for c in base().chunks if c.offset + c.length <= keep]
    kept_msgs = [m for c in whole for m in c.messages]
    # an episode is intact if every message of it lies in the complete chunks
    intact = ALL - {EPISODE_OF[i] for i in range(len(kept_msgs), len(GOOD))}
    with workdir() as d:
        bag = copy_with(d, mcap=base().mcap[:keep])
        got = analyze(bag, d / "out", False)
        if keep == len(base().mcap):
            check_analysis(got, frozenset(), must_accept=True)
        else:  # a cut file has no footer: analyze refuses it, pointing to recover
            assert got.code == 2 and "recover" in got.log, got.log
        code, text = recover(bag, d / "rec")
        check_recovery(code, text, d / "rec", kept_msgs)
        if code == 0:
            check_analysis(
                analyze(d / "rec", d / "out2", False),
                ALL - intact,
                must_accept=False,
                present=frozenset(EPISODE_OF[: len(kept_msgs)]),
            )


def prop_metadata(at: int, byte: int, analyze: Analyze = real_analyze) -> None:
    """Replace a byte of metadata.yaml: the episodes are untouched."""
    note(f"BRAITENBERG_FUZZ_SEED={SEED}; metadata.yaml byte {at} := {byte}")
    data = bytearray(base().meta)
    data[at] = byte
    with workdir() as d:
        bag = copy_with(d, meta=bytes(data))
        check_analysis(analyze(bag, d / "out", False), frozenset(), must_accept=False)


def prop_messages(ops: list[tuple[str, int, int]], analyze: Analyze = real_analyze) -> None:
    """Drop, duplicate, swap, cut short or garble messages of a well-formed bag."""
    note(f"BRAITENBERG_FUZZ_SEED={SEED}; ops {ops}")
    msgs = [(m, e) for m, e in zip(GOOD, EPISODE_OF, strict=True)]
    touched: set[int] = set()
    for op, i, k in ops:
        i %= len(msgs)
        (topic, data, lt, pt), ep = msgs[i]
        touched.add(ep)
        if op == "drop":
            del msgs[i]
        elif op == "dup":
            msgs.insert(i, msgs[i])
        elif op == "swap" and i + 1 < len(msgs):
            touched.add(msgs[i + 1][1])
            msgs[i], msgs[i + 1] = msgs[i + 1], msgs[i]
        elif op == "cut":
            msgs[i] = ((topic, data[: max(0, len(data) - k)], lt, pt), ep)
        elif op == "garble":  # the encapsulation or the frame_id length
            b = bytearray(data)
            b[(0, 1, 12, 13, 14, 15)[k % 6]] ^= 0x80
            msgs[i] = ((topic, bytes(b), lt, pt), ep)
    with workdir() as d:
        bag = write_messages(d / "bag", [m for m, _e in msgs], custom_data=CUSTOM, chunk_size=CHUNK)
        check_analysis(analyze(bag, d / "out", False), frozenset(touched), must_accept=False)


@st.composite
def flip_offsets(draw: st.DrawFn) -> int:
    """Anywhere in the file, or (half of the time) inside a chunk, headers included."""
    size = len(base().mcap)
    if draw(st.booleans()):
        return draw(st.integers(0, size - 1))
    c = base().chunks[draw(st.integers(0, len(base().chunks) - 1))]
    return c.offset + draw(st.integers(0, c.length - 1))


@fuzz(1.0)
@given(at=flip_offsets(), mask=st.integers(1, 255), skip=st.booleans())
def test_bit_flip_in_the_mcap_file(at, mask, skip):
    prop_flip(at, mask, skip)


@fuzz(0.4)
@given(keep=st.integers(0, 10**9))
def test_truncated_mcap_file(keep):
    prop_cut(keep % (len(base().mcap) + 1))


@fuzz(0.4)
@given(where=st.integers(0, 10**9), byte=st.integers(0, 255))
def test_byte_of_metadata_yaml_replaced(where, byte):
    prop_metadata(where % len(base().meta), byte)


@fuzz(0.4)
@given(
    ops=st.lists(
        st.tuples(
            st.sampled_from(["drop", "dup", "swap", "cut", "garble"]),
            st.integers(0, len(GOOD) - 1),
            st.integers(1, 64),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_dropped_duplicated_reordered_and_bad_messages(ops):
    prop_messages(ops)


@fuzz(0.3)
@given(
    text=st.one_of(
        st.text(max_size=200),
        st.sampled_from(
            [
                "[1, 2",
                "&a [*a]",
                "a: &a x\nb: *a",
                "- 1\n- 2",
                "/**: 3",
                "/**:\n  ros__parameters:\n    step: -1",
                "{" * 200,
                "\x00\xff",
            ]
        ),
    )
)
def test_bad_custom_data(text):
    note(f"BRAITENBERG_FUZZ_SEED={SEED}")
    with workdir() as d:
        bag = write_messages(d / "bag", GOOD, custom_data={"scenario": text})
        got = real_analyze(bag, d / "out", False)
        assert (got.code == 2 and "ERROR" in got.log) or text == CUSTOM["scenario"], got.log


def test_the_undamaged_bag_passes_the_oracle():
    with workdir() as d:
        bag = copy_with(d)
        for skip in (False, True):
            got = real_analyze(bag, d / f"out{skip}", skip)
            assert got.code == 0 and got.files == reference(ALL).files
            check_analysis(got, frozenset(), must_accept=True)
        check_recovery(
            *real_recover(bag, d / "rec"), d / "rec", [m for c in base().chunks for m in c.messages]
        )
        assert len(reference(ALL).files) == 3


# ---------------------------------------------------------------- planted faults
def refuse_everything(bag: Path, out: Path, skip: bool) -> Outcome:
    return Outcome(2, "ERROR the bag is refused (planted fault)")


def lose_last_episode(bag: Path, out: Path, skip: bool) -> Outcome:
    """Answer as for the undamaged bag without its last episode, and say nothing."""
    want = reference(ALL - {N_EP - 1})
    return Outcome(want.code, "", want.files)


def recover_nothing(bag: Path, out: Path) -> tuple[int, str]:
    write_messages(out, [], custom_data=CUSTOM)
    return 0, ""


def _caught(prop: Callable, strategy: dict, **faulty: Callable) -> bool:
    """Whether Hypothesis finds a failing example of ``prop`` with the faulty callables."""

    @seed(SEED)
    @settings(PROFILE, max_examples=30, phases=[Phase.generate])
    @given(**strategy)
    def run(**kw):
        prop(**kw, **faulty)

    try:
        run()
    except AssertionError:
        return True
    return False


def test_the_oracle_fails_planted_faults():
    flip = {"at": flip_offsets(), "mask": st.integers(1, 255), "skip": st.just(True)}
    assert _caught(prop_flip, flip, analyze=refuse_everything)
    assert _caught(prop_flip, flip, analyze=lose_last_episode)
    assert _caught(prop_flip, flip, recover=recover_nothing)
    cut = {"keep": st.integers(len(base().mcap) // 2, len(base().mcap))}
    assert _caught(prop_cut, cut, recover=recover_nothing)
    assert _caught(
        prop_metadata,
        {"at": st.integers(0, len(base().meta) - 1), "byte": st.integers(0, 255)},
        analyze=lose_last_episode,
    )
    # ... and the real callables pass the same runs
    assert not _caught(prop_flip, flip)
