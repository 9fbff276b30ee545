"""ROS-free tests of the lff_bringup.bag library: the rosbag2 (Jazzy v9, MCAP) writer, recovery and the fast reader.

Messages are serialized with ``rosbags`` (no rclpy), so these run on any machine with the analysis extras.
Compatibility is checked against what Jazzy's rosbag2 reads (PLATFORM.md, "rosbag2 files without rosbag2"):
every metadata.yaml v9 key, ``<bag>_0.mcap``, Statistics, message and chunk indexes, summary offsets, the
``rosbag2`` metadata record, channel metadata ``offered_qos_profiles``/``topic_type_hash``; and that two
independent readers (rosbags' AnyReader, the ``mcap`` package) read the bag back.
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("mcap")
pytest.importorskip("rosbags")

from mcap.reader import make_reader  # noqa: E402
from rosbags.typesys import Stores, get_types_from_msg, get_typestore  # noqa: E402

from lff_bringup.bag import (  # noqa: E402
    METADATA_V9_KEYS,
    QOS_KEYS,
    TOPIC_METADATA_KEYS,
    BagError,
    BagReader,
    BagWriter,
    MessageDefinitionSource,
    bag_info,
    build_metadata,
    check_bag,
    metadata_problems,
    qos_dict,
    qos_yaml,
    read_metadata_yaml,
    recover,
)
from lff_bringup.bag.metadata import _lib_version  # noqa: E402
from lff_bringup.bag.reader import _flatten_obj  # noqa: E402
from lff_bringup.bag.writer import _FAST_MCAP_VERSIONS  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
LFF_MSGS = ("MasterState", "SlaveState", "OperatorTarget", "PortEnergy", "ChannelStats")


@pytest.fixture(scope="module")
def store():
    """Jazzy type store + our interfaces (from the repo's .msg files, like the installed ones)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    src = MessageDefinitionSource(extra_share_dirs=[REPO / "src"])
    for name in LFF_MSGS:
        full = f"lff_interfaces/msg/{name}"
        text = (REPO / "src" / "lff_interfaces" / "msg" / f"{name}.msg").read_text()
        deps = src.dependencies(text, "lff_interfaces")
        assert all(d.split("/")[0] in ("std_msgs", "builtin_interfaces") for d in deps)
        ts.register(get_types_from_msg(text, full))
    return ts


def _ser(store, msg, typ: str) -> bytes:
    return bytes(store.serialize_cdr(msg, typ))


def _wrench(store, i: int, frame: str = "handle"):
    T = store.types
    return T["geometry_msgs/msg/WrenchStamped"](
        T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](i, 1000 * i % 1_000_000_000), frame),
        T["geometry_msgs/msg/Wrench"](T["geometry_msgs/msg/Vector3"](float(i), -1.0, 0.5),
                                      T["geometry_msgs/msg/Vector3"](0.0, 0.0, 2.0 * i)))


def _twist(store, i: int):
    T = store.types
    V = T["geometry_msgs/msg/Vector3"]
    return T["geometry_msgs/msg/Twist"](V(0.001 * i, 0.0, 0.0), V(0.0, 0.0, -0.5 * i))


def _energy(store, i: int, n: int = 1):
    T = store.types
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    a = np.arange(n, dtype=np.float64) + i
    return T["lff_interfaces/msg/PortEnergy"](H(Tm(0, i), "m"), i, a, -a, 0.1 * a)


def _master_state(store, i: int, n_dof: int = 1, state: str = "active", fault: str = ""):
    T = store.types
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    f = (lambda k: np.full(n_dof, i + 0.01 * k, dtype=np.float64))
    return T["lff_interfaces/msg/MasterState"](
        H(Tm(i // 1000, (i % 1000) * 1_000_000), "master"), i, state, "logistic", "tdpa",
        *(f(k) for k in range(13)), np.array([i % 2 == 0] * n_dof, dtype=np.bool_), 3 * i, fault)


def _write_sample_bag(path: Path, store, n: int = 2000, **writer_kw) -> dict[str, int]:
    w = BagWriter(path, **writer_kw)
    qos = [qos_dict(reliability=1, durability=2)]
    cw = w.add_topic("/lff/master/ft_wrench", "geometry_msgs/msg/WrenchStamped", offered_qos_profiles=qos)
    ct = w.add_topic("/lff/master/device_twist", "geometry_msgs/msg/Twist", offered_qos_profiles=qos)
    ce = w.add_topic("/lff/master/to_slave/energy", "lff_interfaces/msg/PortEnergy", offered_qos_profiles=qos)
    w.add_topic("/lff/unused", "std_msgs/msg/String", offered_qos_profiles=qos)
    t0 = 1_700_000_000_000_000_000
    for i in range(n):
        t = t0 + i * 1_000_000
        w.write(cw, t, _ser(store, _wrench(store, i), "geometry_msgs/msg/WrenchStamped"))
        w.write(ct, t + 10, _ser(store, _twist(store, i), "geometry_msgs/msg/Twist"))
        w.write(ce, t + 20, _ser(store, _energy(store, i), "lff_interfaces/msg/PortEnergy"))
    w.close()
    return {"/lff/master/ft_wrench": n, "/lff/master/device_twist": n, "/lff/master/to_slave/energy": n,
            "/lff/unused": 0}


# --------------------------------------------------------------------------- writer / metadata


def test_metadata_v9_has_every_key_and_counts(tmp_path: Path, store) -> None:
    bag = tmp_path / "run1"
    counts = _write_sample_bag(bag, store)
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "run1_0.mcap"]
    doc = yaml.safe_load((bag / "metadata.yaml").read_text())
    meta = doc["rosbag2_bagfile_information"]
    assert set(meta) == set(METADATA_V9_KEYS)
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == ["run1_0.mcap"]
    assert meta["message_count"] == sum(counts.values())
    assert meta["compression_format"] == "" and meta["compression_mode"] == ""
    assert isinstance(meta["custom_data"], dict)
    assert set(meta["files"][0]) == {"path", "starting_time", "duration", "message_count"}
    assert meta["files"][0]["message_count"] == meta["message_count"]
    assert meta["duration"]["nanoseconds"] == (counts["/lff/master/ft_wrench"] - 1) * 1_000_000 + 20
    got = {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}
    assert got == counts
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        assert set(tm) == set(TOPIC_METADATA_KEYS)
        assert tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"].startswith("RIHS01_") and len(tm["type_description_hash"]) == 71
        assert isinstance(tm["offered_qos_profiles"], list) and tm["offered_qos_profiles"]
        for q in tm["offered_qos_profiles"]:
            assert set(q) == set(QOS_KEYS)
            assert q["reliability"] == "reliable" and q["durability"] == "volatile" and q["history"] == "unknown"
            assert q["deadline"] == {"sec": 9223372036, "nsec": 854775807}
    assert metadata_problems(meta) == []
    assert check_bag(bag) == []


def test_metadata_problems_names_missing_keys() -> None:
    meta = build_metadata(relative_path="x_0.mcap", topics=[], starting_time_ns=0, duration_ns=0,
                                message_count=0)
    assert metadata_problems(meta) == []
    for key in METADATA_V9_KEYS:
        broken = {k: v for k, v in meta.items() if k != key}
        assert any(key in p for p in metadata_problems(broken)), key


def test_readable_with_rosbags_anyreader(tmp_path: Path, store) -> None:
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "anyreader"
    counts = _write_sample_bag(bag, store, n=500)
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert {t: by_topic[t].msgcount for t in counts} == counts
        assert by_topic["/lff/master/ft_wrench"].digest == store.hash_rihs01("geometry_msgs/msg/WrenchStamped")
        assert by_topic["/lff/master/to_slave/energy"].digest == store.hash_rihs01("lff_interfaces/msg/PortEnergy")
        seqs = []
        last_t = -1
        for conn, t, raw in reader.messages(connections=[by_topic["/lff/master/to_slave/energy"]]):
            msg = reader.deserialize(raw, conn.msgtype)  # types come from the bag's own schemas
            seqs.append(msg.seq)
            assert t >= last_t
            last_t = t
        assert seqs == list(range(500))
        qos = by_topic["/lff/master/ft_wrench"].ext.offered_qos_profiles
        assert qos and qos[0].reliability.name == "RELIABLE"


def test_readable_with_mcap_reader_and_indexed(tmp_path: Path, store) -> None:
    bag = tmp_path / "mcapreader"
    counts = _write_sample_bag(bag, store, n=800)
    with open(bag / "mcapreader_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        st = summary.statistics
        assert st.message_count == sum(counts.values())
        by_id = {cid: ch.topic for cid, ch in summary.channels.items()}
        assert {by_id[c]: n for c, n in st.channel_message_counts.items()} == {k: v for k, v in counts.items() if v}
        assert summary.chunk_indexes and all(ci.message_index_offsets for ci in summary.chunk_indexes)
        for ch in summary.channels.values():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["reliability"] == "reliable"
            sc = summary.schemas[ch.schema_id]
            assert sc.encoding == "ros2msg" and sc.data
        names = {sc.name for sc in summary.schemas.values()}
        assert names == {"geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/Twist",
                         "lff_interfaces/msg/PortEnergy", "std_msgs/msg/String"}
        md = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert len(md) == 1
        inner = yaml.safe_load(md[0].metadata["serialized_metadata"])
        assert inner["version"] == 9 and inner["ros_distro"] == "jazzy" and inner["message_count"] == st.message_count
        assert md[0].metadata["ROS_DISTRO"] == "jazzy"
        n = 0
        last = -1
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            assert message.log_time >= last
            assert message.publish_time == message.log_time
            last = message.log_time
            n += 1
        assert n == st.message_count


def test_schema_is_the_concatenated_msg_text_like_rosbag2() -> None:
    src = MessageDefinitionSource()
    enc, text = src.full_text("geometry_msgs/msg/WrenchStamped")
    assert enc == "ros2msg"
    sections = text.split("\n" + "=" * 80 + "\n")
    heads = [s.split("\n", 1)[0] for s in sections[1:]]
    # depth first, dependencies of each level in sorted order (rosbag2's std::set), each type once
    assert heads == ["MSG: geometry_msgs/Wrench", "MSG: geometry_msgs/Vector3", "MSG: std_msgs/Header",
                     "MSG: builtin_interfaces/Time"]
    msg_file = src.msg_file("geometry_msgs/msg/WrenchStamped")
    if msg_file is not None:  # the installed .msg verbatim (comments included) opens the schema
        assert text.startswith(msg_file.read_text())
    enc, text = src.full_text("lff_interfaces/msg/MasterState")
    assert "float64[] alpha" in text and "MSG: std_msgs/Header" in text
    with pytest.raises(BagError):
        src.full_text("no_such_pkg/msg/Nothing")


def test_type_hash_matches_rosbags(store) -> None:
    src = MessageDefinitionSource()
    for typ in ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/Twist", "rcl_interfaces/msg/ParameterEvent",
                "lff_interfaces/msg/MasterState", "lff_interfaces/msg/PortEnergy"):
        assert src.type_hash(typ) == store.hash_rihs01(typ), typ


def test_qos_dict_names_and_infinite_times() -> None:
    q = qos_dict(history=1, depth=10, reliability=2, durability=1, deadline_ns=1_500_000_000, liveliness=3)
    assert q["history"] == "keep_last" and q["depth"] == 10
    assert q["reliability"] == "best_effort" and q["durability"] == "transient_local"
    assert q["liveliness"] == "manual_by_topic"
    assert q["deadline"] == {"sec": 1, "nsec": 500_000_000}
    assert q["lifespan"] == {"sec": 9223372036, "nsec": 854775807}
    assert list(q) == list(QOS_KEYS)
    back = yaml.safe_load(qos_yaml([q]))
    assert back == [q]


def test_writer_refuses_an_existing_bag(tmp_path: Path, store) -> None:
    bag = tmp_path / "twice"
    _write_sample_bag(bag, store, n=10)
    with pytest.raises(BagError, match="already holds a bag"):
        BagWriter(bag)
    (tmp_path / "empty").mkdir()
    BagWriter(tmp_path / "empty").close()  # an existing empty directory is fine


def test_periodic_flush_closes_chunks(tmp_path: Path, store) -> None:
    bag = tmp_path / "flush"
    w = BagWriter(bag, flush_period_s=0.05)
    cid = w.add_topic("/lff/x", "geometry_msgs/msg/Twist")
    data = _ser(store, _twist(store, 1), "geometry_msgs/msg/Twist")
    sizes = []
    t_end = time.monotonic() + 0.5
    i = 0
    while time.monotonic() < t_end:
        w.write(cid, 1_000_000 + i, data)
        i += 1
        if i % 50 == 0:
            time.sleep(0.005)
            w.tick()
            sizes.append(w.path.stat().st_size)
    assert w.flushes >= 5
    assert sizes[-1] > sizes[0] > 0  # data reaches the file while recording, not only at close
    w.close()


# --------------------------------------------------------------------------- recovery


def _flushed_bag(path: Path, store, batches: int = 5, per_batch: int = 300) -> tuple[Path, list[int]]:
    """A bag whose writer was "killed": flushed after each batch, then the file left without summary.

    Returns the MCAP path and the file size after each flush."""
    w = BagWriter(path, flush_period_s=3600.0)
    cid = w.add_topic("/lff/master/state", "lff_interfaces/msg/MasterState")
    cw = w.add_topic("/lff/master/ft_wrench", "geometry_msgs/msg/WrenchStamped")
    sizes = []
    k = 0
    for _ in range(batches):
        for _ in range(per_batch):
            t = 1_700_000_000_000_000_000 + k * 1_000_000
            w.write(cid, t, _ser(store, _master_state(store, k), "lff_interfaces/msg/MasterState"))
            w.write(cw, t, _ser(store, _wrench(store, k), "geometry_msgs/msg/WrenchStamped"))
            k += 1
        w.flush()
        sizes.append(w.path.stat().st_size)
    # messages after the last flush are in the open chunk: lost, like a kill -9 would lose them
    for _ in range(per_batch // 2):
        w.write(cid, 1_800_000_000_000_000_000 + k, _ser(store, _master_state(store, k), "lff_interfaces/msg/MasterState"))
        k += 1
    w._stream.flush()
    os.fsync(w._stream.fileno())
    return w.path, sizes


def test_recover_after_truncation_mid_chunk(tmp_path: Path, store) -> None:
    bag = tmp_path / "crashed"
    path, sizes = _flushed_bag(bag, store)
    per_batch = 300
    # cut in the middle of the 5th chunk: chunks 1-4 (1200 ticks) survive
    cut = (sizes[3] + sizes[4]) // 2
    with open(path, "r+b") as f:
        f.truncate(cut)
    assert check_bag(bag)  # not finalised: no metadata.yaml, no summary
    info = bag_info(bag)
    assert not info["finalised"] and info["topics"]["/lff/master/state"]["count"] == 4 * per_batch

    report = recover(bag)
    assert report.action == "rewritten"
    assert report.message_count == 2 * 4 * per_batch
    assert report.lost_bytes == cut - sizes[3]
    assert Path(report.backup).exists() and Path(report.backup).stat().st_size == cut
    assert check_bag(bag) == []
    meta = read_metadata_yaml(bag)
    assert meta["custom_data"]["lff.recovered"] == "true"
    cols = BagReader(bag).arrays("/lff/master/state")
    assert cols["seq"].tolist() == list(range(4 * per_batch))

    again = recover(bag)  # idempotent
    assert again.action == "none" and again.message_count == report.message_count
    assert check_bag(bag) == []


def test_recover_keeps_everything_flushed(tmp_path: Path, store) -> None:
    bag = tmp_path / "killed"
    _path, _sizes = _flushed_bag(bag, store, batches=3, per_batch=200)
    report = recover(bag, backup=False)
    assert report.action == "rewritten" and report.message_count == 2 * 3 * 200
    assert not list(bag.glob("*.orig"))
    assert check_bag(bag) == []


def test_recover_valid_bag_writes_missing_metadata(tmp_path: Path, store) -> None:
    bag = tmp_path / "nometa"
    counts = _write_sample_bag(bag, store, n=100)
    (bag / "metadata.yaml").unlink()
    report = recover(bag)
    assert report.action == "metadata"
    assert report.topics == counts
    assert check_bag(bag) == []
    assert recover(bag).action == "none"


def test_recover_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="not a directory"):
        recover(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        recover(tmp_path / "empty")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="magic"):
        recover(junk)


# --------------------------------------------------------------------------- fast reader


def test_fast_reader_matches_rosbags_field_by_field(tmp_path: Path, store) -> None:
    """Varying string lengths, ragged and empty sequences, bools, nested types: the vectorised decoder agrees
    with the rosbags deserializer on every field; sequences of strings (ChannelStats) take the fallback."""
    bag = tmp_path / "fields"
    w = BagWriter(bag)
    cm = w.add_topic("/m", "lff_interfaces/msg/MasterState")
    ce = w.add_topic("/e", "lff_interfaces/msg/PortEnergy")
    cs = w.add_topic("/s", "lff_interfaces/msg/ChannelStats")
    cw = w.add_topic("/w", "geometry_msgs/msg/WrenchStamped")
    rng = np.random.default_rng(3)
    T = store.types
    H, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    expected: dict[str, list] = {"/m": [], "/e": [], "/s": [], "/w": []}
    states = ["active", "ready", "fault", "", "waiting-for-a-long-time"]
    for i in range(600):
        t = 1_000_000_000 + i
        n_dof = 1 if i < 300 else int(rng.integers(0, 4))  # constant, then ragged (incl. empty) sequences
        m = _master_state(store, i, n_dof=n_dof, state=states[i % len(states)], fault="x" * (i % 7))
        w.write(cm, t, _ser(store, m, "lff_interfaces/msg/MasterState"))
        expected["/m"].append(m)
        e = _energy(store, i, n=int(rng.integers(0, 3)))
        w.write(ce, t, _ser(store, e, "lff_interfaces/msg/PortEnergy"))
        expected["/e"].append(e)
        wr = _wrench(store, i, frame="f" * (i % 5))
        w.write(cw, t, _ser(store, wr, "geometry_msgs/msg/WrenchStamped"))
        expected["/w"].append(wr)
        if i % 50 == 0:
            s = T["lff_interfaces/msg/ChannelStats"](H(Tm(i, 0), ""), ["/a", "/bb"], ["forward", "backward"],
                                                      *(np.array([0.01 * i, 0.02]) for _ in range(4)),
                                                      *(np.array([i, 2 * i], dtype=np.uint64) for _ in range(3)))
            w.write(cs, t, _ser(store, s, "lff_interfaces/msg/ChannelStats"))
            expected["/s"].append(s)
    w.close()
    reader = BagReader(bag)

    def check(topic: str) -> None:
        cols = reader.arrays(topic)
        msgs = expected[topic]
        lists: dict[str, list] = {}
        for msg in msgs:
            _flatten_obj(msg, "", lists)
        assert set(cols) - {"log_time"} == set(lists), topic
        for name, vals in lists.items():
            got = cols[name]
            assert len(got) == len(vals), name
            for g, v in zip(got, vals):
                if isinstance(v, np.ndarray):
                    assert np.array_equal(np.asarray(g), v), (topic, name, g, v)
                elif isinstance(v, list):
                    assert list(g) == v, (topic, name)
                else:
                    assert g == v, (topic, name, g, v)

    for topic in expected:
        check(topic)
    cols = reader.arrays("/m")
    assert cols["alpha"].dtype == object  # ragged part -> one array per message
    assert cols["state"].dtype.kind == "U"
    assert reader.arrays("/w")["wrench.force.x"].dtype == np.float64


def test_fast_reader_100k_messages_well_under_a_second(tmp_path: Path, store) -> None:
    bag = tmp_path / "big"
    w = BagWriter(bag)
    topics = {
        "/lff/master/ft_wrench": ("geometry_msgs/msg/WrenchStamped", _ser(store, _wrench(store, 7), "geometry_msgs/msg/WrenchStamped")),
        "/lff/master/device_twist": ("geometry_msgs/msg/Twist", _ser(store, _twist(store, 7), "geometry_msgs/msg/Twist")),
        "/lff/master/to_slave/energy": ("lff_interfaces/msg/PortEnergy", _ser(store, _energy(store, 7), "lff_interfaces/msg/PortEnergy")),
        "/lff/master/state": ("lff_interfaces/msg/MasterState", _ser(store, _master_state(store, 7), "lff_interfaces/msg/MasterState")),
    }
    cids = {t: w.add_topic(t, typ) for t, (typ, _) in topics.items()}
    n = 25_000
    for i in range(n):
        for t, (_, data) in topics.items():
            w.write(cids[t], 1_000_000_000 + i * 1_000_000, data)
    w.close()
    elapsed = float("inf")
    for _ in range(3):  # best of 3: other test processes share this 2-core machine
        t0 = time.perf_counter()
        reader = BagReader(bag)
        cols = {t: reader.arrays(t) for t in topics}
        elapsed = min(elapsed, time.perf_counter() - t0)
    total = sum(len(c["log_time"]) for c in cols.values())
    print(f"read {total} messages in {elapsed * 1e3:.0f} ms ({total / elapsed:,.0f} msg/s)")
    assert total == 4 * n
    assert np.all(cols["/lff/master/ft_wrench"]["wrench.torque.z"] == 14.0)
    assert elapsed < 1.0


def test_reader_reads_an_unfinalised_bag(tmp_path: Path, store) -> None:
    bag = tmp_path / "open"
    _flushed_bag(bag, store, batches=2, per_batch=100)
    reader = BagReader(bag)
    assert reader.topics["/lff/master/state"]["count"] == 200
    assert reader.arrays("/lff/master/state")["seq"].tolist() == list(range(200))
    assert reader.arrays("/lff/master/ft_wrench")["header.stamp.sec"].tolist() == list(range(200))


def test_reader_errors(tmp_path: Path, store) -> None:
    bag = tmp_path / "r"
    _write_sample_bag(bag, store, n=5)
    with pytest.raises(BagError, match="not in"):
        BagReader(bag).raw("/nope")
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "nothing")
    shutil.rmtree(bag)
    bag.mkdir()
    with pytest.raises(BagError, match="no .mcap"):
        BagReader(bag)


def test_fast_chunk_builder_writes_the_same_bytes_as_the_stock_writer(tmp_path: Path, store) -> None:
    """The recorder's faster chunk builder (installed only for the pinned mcap version) is byte-identical."""
    files = []
    for fast in (False, True):
        bag = tmp_path / ("fast" if fast else "stock") / "same"
        w = BagWriter(bag, flush_period_s=3600.0, fast=fast)
        assert w.fast_path is (fast and _lib_version("mcap") in _FAST_MCAP_VERSIONS)
        cids = [w.add_topic("/lff/master/state", "lff_interfaces/msg/MasterState"),
                w.add_topic("/lff/master/ft_wrench", "geometry_msgs/msg/WrenchStamped")]
        for k in range(700):
            t = 1_700_000_000_000_000_000 + k * 1_000_000
            w.write(cids[0], t, _ser(store, _master_state(store, k, state="ab"[k % 2]), "lff_interfaces/msg/MasterState"))
            w.write(cids[1], t + 7, _ser(store, _wrench(store, k), "geometry_msgs/msg/WrenchStamped"))
            if k % 200 == 199:
                w.flush()
        w.close()
        files.append((bag / "same_0.mcap").read_bytes())
    assert files[0] == files[1]
