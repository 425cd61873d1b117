#!/usr/bin/env python3
"""Check that the MCAP bags ff3d writes decode with two independent ROS 2 decoders.

Usage:
    python check_bags.py --ff3d target/release/ff3d BAG_OR_DIR [...]

Directories are globbed (not recursively) for *.mcap.  For every bag:

* ``FF3D info --dump`` gives ff3d's own decoding of every message as JSON lines;
* ``rosbags`` (rosbag2 Reader on the bare .mcap, types registered from the bag's
  own ros2msg definitions) and ``mcap_ros2`` (mcap reader + mcap_ros2
  DecoderFactory) must each decode every message;
* both decodings are compared field by field with ff3d's JSON;
* bag-level ROS 2 conventions are checked (profile, schema and message
  encodings, schema names, QoS metadata, summary statistics, CRCs, standard
  message definitions against rosbags' ROS 2 Humble store, byte-exact CDR
  re-serialisation).

First, ff3d's own copies of the standard definitions (src/msgs/defs, those of types no bag
carries included) are checked against the same store.

Prints one line per bag, up to MAX_PRINTED problem lines per bag, then
``N passed, M failed`` (bags; the definition files count as one failure).  Exits 1 if any
bag or the definitions failed, or no bag was found.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import re
import subprocess
import sys
import tempfile
import zlib
from collections import Counter
from pathlib import Path

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message as McapMessage
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

MAX_PRINTED = 20
REL_TOL = 1e-6
ABS_TOL = 1e-9
SCHEMA_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*/msg/[A-Za-z][A-Za-z0-9_]*$")
# Standard message definitions embedded in the bag must match real ROS 2 ones.
REFERENCE_STORE = Stores.ROS2_HUMBLE

REPO_ROOT = Path(__file__).resolve().parents[2]


class Problems:
    """Collects the problems of one bag; prints the first MAX_PRINTED."""

    def __init__(self, bag: Path):
        self.bag = bag
        self.count = 0

    def add(self, where: str, what: str) -> None:
        self.count += 1
        if self.count <= MAX_PRINTED:
            print(f"  FAIL {self.bag}: {where}: {what}")
        elif self.count == MAX_PRINTED + 1:
            print(f"  ... (further problems in {self.bag} not printed)")


# ---------------------------------------------------------------- values


def is_message(value) -> bool:
    """A decoded ROS message: a rosbags dataclass or an mcap_ros2 slots object."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return True
    return hasattr(value, "__slots__") and not isinstance(value, (str, bytes))


def message_fields(value) -> dict:
    if dataclasses.is_dataclass(value):
        # rosbags: constants and __msgtype__ are annotated 'ClassVar[...]' (as a string,
        # which dataclasses does not recognise), the message fields are not.
        return {f.name: getattr(value, f.name) for f in dataclasses.fields(value)
                if "ClassVar" not in str(f.type)}
    return {name: getattr(value, name) for name in value.__slots__}


def as_bytes(value):
    """bytes for a byte array (bytes, memoryview, numpy uint8 array), else None."""
    if isinstance(value, (bytes, bytearray, memoryview)):
        return bytes(value)
    dtype = getattr(value, "dtype", None)
    if dtype is not None and dtype.kind == "u" and dtype.itemsize == 1:
        return value.tobytes()
    return None


def as_list(value):
    """A plain list for a list, tuple or numpy array, else None."""
    if isinstance(value, (list, tuple)):
        return list(value)
    if hasattr(value, "dtype") and hasattr(value, "tolist"):
        return value.tolist()
    return None


def short(value) -> str:
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def compare(expected, actual, path: str, diffs: list) -> None:
    """Compare ff3d's JSON value with a decoder's value; append (path, exp, act)."""
    if hasattr(actual, "dtype") and not hasattr(actual, "__len__"):
        actual = actual.item()  # numpy scalar

    if is_message(actual):
        if not isinstance(expected, dict):
            diffs.append((path, expected, f"<message {type(actual).__name__}>"))
            return
        fields = message_fields(actual)
        if set(expected) != set(fields):
            missing = sorted(set(fields) - set(expected))
            extra = sorted(set(expected) - set(fields))
            diffs.append((path or "<msg>", f"lacks fields {missing} and has extra fields {extra}",
                          f"has fields {sorted(fields)}"))
        for name in sorted(set(expected) & set(fields)):
            compare(expected[name], fields[name], f"{path}.{name}" if path else name, diffs)
        return

    raw = as_bytes(actual)
    if raw is not None:
        if isinstance(expected, dict) and set(expected) == {"len", "crc32"}:
            got = {"len": len(raw), "crc32": zlib.crc32(raw)}
            if got != expected:
                diffs.append((path, expected, got))
        elif isinstance(expected, list):
            if list(raw) != expected:
                diffs.append((path, short(expected), short(list(raw))))
        else:
            diffs.append((path, expected, f"<{len(raw)} bytes>"))
        return

    items = as_list(actual)
    if items is not None:
        if not isinstance(expected, list):
            diffs.append((path, short(expected), f"<array of {len(items)}>"))
            return
        if len(expected) != len(items):
            diffs.append((path + ".length", len(expected), len(items)))
            return
        for i, (exp, act) in enumerate(zip(expected, items)):
            compare(exp, act, f"{path}[{i}]", diffs)
        return

    if isinstance(actual, bool) or isinstance(expected, bool):
        if not (isinstance(actual, bool) and isinstance(expected, bool) and actual == expected):
            diffs.append((path, expected, actual))
    elif isinstance(actual, int):
        if isinstance(expected, bool) or not isinstance(expected, int) or expected != actual:
            diffs.append((path, expected, actual))
    elif isinstance(actual, float):  # ff3d may print an integral float64 as an int
        if math.isnan(actual):
            if not (expected is None or (isinstance(expected, float) and math.isnan(expected))):
                diffs.append((path, expected, actual))
        elif not isinstance(expected, (int, float)) or isinstance(expected, bool):
            diffs.append((path, expected, actual))
        elif not math.isclose(expected, actual, rel_tol=REL_TOL, abs_tol=ABS_TOL):
            diffs.append((path, expected, actual))
    elif isinstance(actual, str):
        if expected != actual:
            diffs.append((path, short(expected), short(actual)))
    else:
        diffs.append((path, short(expected), f"<unexpected {type(actual).__name__}: {short(actual)}>"))


# ---------------------------------------------------------------- ff3d dump


def ff3d_dump(ff3d: str, bag: Path, problems: Problems) -> list[dict] | None:
    with tempfile.TemporaryDirectory() as tmp:
        dump = Path(tmp) / "dump.jsonl"
        try:
            proc = subprocess.run([ff3d, "info", "--dump", str(dump), str(bag)],
                                  capture_output=True, text=True)
        except OSError as err:
            problems.add("ff3d info --dump", f"cannot run {ff3d}: {err}")
            return None
        if proc.returncode != 0:
            problems.add("ff3d info --dump", f"exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
            return None
        records = []
        for lineno, line in enumerate(dump.read_text().splitlines(), 1):
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as err:
                problems.add(f"dump line {lineno}", f"not JSON: {err}")
        return records


# ---------------------------------------------------------------- bag level


def check_conventions(bag: Path, problems: Problems) -> None:
    """MCAP ros2 profile conventions, summary statistics and CRCs (mcap library)."""
    with open(bag, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        if header.profile != "ros2":
            problems.add("header", f"profile {header.profile!r}, expected 'ros2'")
        summary = reader.get_summary()
    if summary is None:
        problems.add("summary", "bag has no summary section")
        return

    for schema in summary.schemas.values():
        where = f"schema {schema.id} {schema.name!r}"
        if schema.encoding != "ros2msg":
            problems.add(where, f"encoding {schema.encoding!r}, expected 'ros2msg'")
        if not SCHEMA_NAME_RE.match(schema.name):
            problems.add(where, "name is not of the form pkg/msg/Name")
    for channel in summary.channels.values():
        where = f"channel {channel.id} {channel.topic}"
        if channel.message_encoding != "cdr":
            problems.add(where, f"message_encoding {channel.message_encoding!r}, expected 'cdr'")
        if "offered_qos_profiles" not in channel.metadata:
            problems.add(where, f"metadata has no offered_qos_profiles: {channel.metadata}")
        if channel.schema_id not in summary.schemas:
            problems.add(where, f"schema_id {channel.schema_id} is not in the summary")

    # Read every record linearly, validating chunk and data-section CRCs, and
    # compare what is there with the summary statistics.
    counts: Counter = Counter()
    times = []
    try:
        with open(bag, "rb") as f:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, McapMessage):
                    counts[record.channel_id] += 1
                    times.append(record.log_time)
    except Exception as err:  # noqa: BLE001 - any failure to read is a finding
        problems.add("linear read", f"{type(err).__name__}: {err}")
        return
    stats = summary.statistics
    if stats is None:
        problems.add("summary", "no statistics record")
        return
    if stats.message_count != sum(counts.values()):
        problems.add("statistics", f"message_count {stats.message_count}, bag holds {sum(counts.values())}")
    if dict(stats.channel_message_counts) != dict(counts):
        problems.add("statistics", f"channel_message_counts {dict(stats.channel_message_counts)}, "
                                   f"bag holds {dict(counts)}")
    if times and (stats.message_start_time, stats.message_end_time) != (min(times), max(times)):
        problems.add("statistics", f"time range {stats.message_start_time}..{stats.message_end_time}, "
                                   f"messages span {min(times)}..{max(times)}")


def check_reference_definitions(typestore, problems: Problems) -> None:
    """Standard types defined in the bag must match rosbags' built-in ROS 2 store."""
    reference = get_typestore(REFERENCE_STORE)
    for name, (consts, fields) in sorted(typestore.fielddefs.items()):
        if name not in reference.fielddefs:
            continue  # vision_msgs, ff3d_msgs: nothing to compare with
        ref_consts, ref_fields = reference.fielddefs[name]
        where = f"definition {name}"
        if list(consts) != list(ref_consts):
            problems.add(where, f"constants {consts} vs {REFERENCE_STORE.name} {ref_consts}")
        if [f[0] for f in fields] != [f[0] for f in ref_fields]:
            problems.add(where, f"fields {[f[0] for f in fields]} vs "
                                f"{REFERENCE_STORE.name} {[f[0] for f in ref_fields]}")
            continue
        for (field, typ), (_, ref_typ) in zip(fields, ref_fields):
            if typ != ref_typ:
                problems.add(where, f"field {field}: {typ} vs {REFERENCE_STORE.name} {ref_typ}")


# ---------------------------------------------------------------- decoders


def decode_rosbags(bag: Path, problems: Problems):
    """Yield (topic, msgtype, log_time, publish_time, message) decoded by rosbags."""
    typestore = get_typestore(Stores.EMPTY)
    with RosbagsReader(bag) as reader:
        for conn in reader.connections:
            try:
                typestore.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            except Exception as err:  # noqa: BLE001
                problems.add(f"rosbags {conn.topic}",
                             f"cannot register {conn.msgtype}: {type(err).__name__}: {err}\n"
                             f"--- definition ---\n{conn.msgdef.data}")
        check_reference_definitions(typestore, problems)
        for conn, log_time, raw in reader.messages():
            try:
                message = typestore.deserialize_cdr(raw, conn.msgtype)
            except Exception as err:  # noqa: BLE001
                yield conn.topic, conn.msgtype, log_time, None, err
                continue
            # Byte-exact re-serialisation catches odd padding or trailing bytes.
            again = bytes(typestore.serialize_cdr(message, conn.msgtype))
            if again != bytes(raw):
                at = next((i for i, (a, b) in enumerate(zip(raw, again)) if a != b),
                          min(len(raw), len(again)))
                problems.add(f"{conn.topic} @{log_time}",
                             f"rosbags re-serialises {conn.msgtype} differently: "
                             f"{len(raw)} vs {len(again)} bytes, first difference at byte {at}: "
                             f"bag {bytes(raw[at:at + 16]).hex()} rosbags {again[at:at + 16].hex()}")
            yield conn.topic, conn.msgtype, log_time, None, message


def decode_mcap_ros2(bag: Path, problems: Problems):
    """Yield (topic, msgtype, log_time, publish_time, message) decoded by mcap_ros2.

    Same as McapReader.iter_decoded_messages, but decoding one message at a
    time so that one undecodable message does not hide the rest.
    """
    factory = DecoderFactory()
    with open(bag, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[factory])
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            name = schema.name if schema else None
            try:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is None:
                    raise ValueError(f"no decoder for encoding {channel.message_encoding!r} "
                                     f"schema {name!r} ({schema.encoding if schema else None})")
                decoded = decoder(message.data)
            except Exception as err:  # noqa: BLE001
                decoded = err
            yield channel.topic, name, message.log_time, message.publish_time, decoded


# ---------------------------------------------------------------- one bag


def check_bag(ff3d: str, bag: Path) -> bool:
    problems = Problems(bag)
    check_conventions(bag, problems)

    records = ff3d_dump(ff3d, bag, problems) or []
    expected = {}  # (topic, log_time, index among equal keys) -> (dump line, record)
    seen = Counter()
    for n, rec in enumerate(records):
        key = (rec["topic"], rec["log_time"])
        expected[key + (seen[key],)] = (n, rec)
        seen[key] += 1
        if rec.get("error") is not None:
            problems.add(f"{rec['topic']} msg #{n}", f"ff3d cannot decode its own message: {rec['error']}")
    ff3d_counts = Counter(rec["topic"] for rec in records)

    summaries = []
    for decoder_name, messages in (("rosbags", decode_rosbags(bag, problems)),
                                   ("mcap_ros2", decode_mcap_ros2(bag, problems))):
        index = Counter()
        matched = set()
        counts = Counter()
        decoded_ok = 0
        try:
            for topic, msgtype, log_time, publish_time, message in messages:
                counts[topic] += 1
                key = (topic, log_time)
                full_key = key + (index[key],)
                index[key] += 1
                if full_key not in expected:
                    problems.add(f"{topic} @{log_time}", f"{decoder_name} reads a message ff3d's dump lacks")
                    continue
                matched.add(full_key)
                n, rec = expected[full_key]
                where = f"{topic} msg #{n} ({decoder_name})"
                if isinstance(message, Exception):
                    problems.add(where, f"cannot decode {msgtype}: {type(message).__name__}: {message}")
                    continue
                decoded_ok += 1
                if msgtype != rec["type"]:
                    problems.add(where, f"type: ff3d {rec['type']!r} vs {msgtype!r}")
                if publish_time is not None and publish_time != rec["publish_time"]:
                    problems.add(where, f"publish_time: ff3d {rec['publish_time']} vs {publish_time}")
                if rec.get("msg") is None:
                    continue
                diffs = []
                compare(rec["msg"], message, "", diffs)
                for path, exp, act in diffs:
                    problems.add(f"{where} field {path}", f"ff3d {exp} vs {decoder_name} {act}")
        except Exception as err:  # noqa: BLE001 - a reader that gives up is a finding
            problems.add(decoder_name, f"reading stopped: {type(err).__name__}: {err}")
        unread = sorted(expected[k][0] for k in expected.keys() - matched)
        if len(unread) > 5:
            problems.add(decoder_name, f"did not read {len(unread)} of ff3d's messages: #{unread[:5]}...")
        for n in unread if len(unread) <= 5 else []:
            rec = records[n]
            problems.add(f"{rec['topic']} msg #{n}", f"{decoder_name} did not read it (log_time {rec['log_time']})")
        if counts != ff3d_counts:
            for topic in sorted(set(counts) | set(ff3d_counts)):
                if counts[topic] != ff3d_counts[topic]:
                    problems.add(f"{topic}", f"count: ff3d {ff3d_counts[topic]} vs {decoder_name} {counts[topic]}")
        summaries.append(f"{decoder_name} {decoded_ok}/{len(records)}")

    status = "PASS" if problems.count == 0 else "FAIL"
    print(f"{status} {bag}: {len(records)} messages on {len(ff3d_counts)} topics; decoded and matched: "
          f"{', '.join(summaries)}; {problems.count} problems")
    return problems.count == 0


def find_bags(args: list[str]) -> tuple[list[Path], int]:
    bags, missing = [], 0
    for arg in args:
        path = Path(arg)
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                print(f"FAIL {path}: no *.mcap in this directory")
                missing += 1
            bags.extend(found)
        elif path.is_file():
            bags.append(path)
        else:
            print(f"FAIL {path}: no such file or directory")
            missing += 1
    return bags, missing


def check_definition_files() -> bool:
    """ff3d's own copies of the standard definitions (src/msgs/defs), those of the types no bag
    carries included (rcl_interfaces/Log, /rosout's), match rosbags' built-in ROS 2 store."""
    where = REPO_ROOT / "src/msgs/defs"
    problems = Problems(where)
    typestore = get_typestore(Stores.EMPTY)
    files = sorted(where.glob("*__*.msg"))
    for f in files:
        pkg, name = f.stem.split("__")
        try:
            typestore.register(get_types_from_msg(f.read_text(), f"{pkg}/msg/{name}"))
        except Exception as err:  # noqa: BLE001
            problems.add(f.name, f"cannot register: {type(err).__name__}: {err}")
    check_reference_definitions(typestore, problems)
    if not files:
        problems.add("definitions", "no definition files")
    if problems.count == 0:
        compared = len(set(typestore.fielddefs) & set(get_typestore(REFERENCE_STORE).fielddefs))
        print(f"PASS {where}: {len(files)} definitions, the {compared} that {REFERENCE_STORE.name}'s store has match it")
    return problems.count == 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ff3d", default=str(REPO_ROOT / "target/release/ff3d"),
                        help="ff3d binary (default: target/release/ff3d)")
    parser.add_argument("bags", nargs="*", metavar="BAG_OR_DIR")
    args = parser.parse_args()

    bags, failed = find_bags(args.bags)
    if not args.bags:
        print("no bag given")
    passed = 0
    if not check_definition_files():
        failed += 1
    for bag in bags:
        if check_bag(args.ff3d, bag):
            passed += 1
        else:
            failed += 1
    print(f"{passed} passed, {failed} failed")
    return 1 if failed or not bags else 0


if __name__ == "__main__":
    sys.exit(main())
