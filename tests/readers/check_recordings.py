"""Reads ites recordings with the official MCAP library for Python and checks them against
Foxglove's published JSON Schemas (docs/recording.md, "Read by real readers").

    python check_recordings.py FOXGLOVE_SCHEMAS.json FILE[=KIND] ...

For every file: the header's profile, the `ites` metadata, the channels (topics, message
encodings, schema names and encodings), message counts (the summary's statistics against a
count of the messages read, and the JSON metric channels against the binary channel's STEP
and UPDT messages), log times that never go back, and every JSON message parsed and
validated against the schema embedded in the file (JSON Schema 2020-12) and, for the
`foxglove.*` schemas, against Foxglove's own. KIND `resumed` also expects the start
checkpoint attachment; `scene` expects scene messages. Exits 1 on the first failure.
"""

import json
import sys
from collections import Counter

import jsonschema
from mcap.reader import make_reader

CHANNELS = {
    # topic: (message encoding, schema name, schema encoding)
    "ites.step.v1": ("ites.step.v1", "", ""),
    "/ites/step": ("json", "ites.StepMetrics", "jsonschema"),
    "/ites/update": ("json", "ites.UpdateMetrics", "jsonschema"),
    "/ites/episode": ("json", "ites.EpisodeMetrics", "jsonschema"),
    "/ites/scene": ("json", "foxglove.SceneUpdate", "jsonschema"),
    "/ites/log": ("json", "foxglove.Log", "jsonschema"),
}
METADATA_KEYS = {
    "format_version", "kernel_version", "config", "config_hash", "seed", "env", "env_version",
    "obs_dim", "goal_dim", "action_dim", "start",
}


def fail(path, msg):
    print(f"FAIL {path}: {msg}")
    sys.exit(1)


def check(path, kind, foxglove):
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        if header.profile != "ites":
            fail(path, f"profile {header.profile!r}")
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail(path, "no summary with statistics")
        metas = [m for m in reader.iter_metadata() if m.name == "ites"]
        if len(metas) != 1:
            fail(path, f"{len(metas)} ites metadata records")
        meta = metas[0].metadata
        if set(meta) != METADATA_KEYS:
            fail(path, f"metadata keys {sorted(meta)}")
        if meta["format_version"] != "1":
            fail(path, f"format version {meta['format_version']}")
        attachments = [a.name for a in reader.iter_attachments()]
        want_start = kind == "resumed"
        if (meta["start"] == "start.ckpt") != want_start or (("start.ckpt" in attachments) != want_start):
            fail(path, f"start {meta['start']!r}, attachments {attachments}")

        by_topic = {}
        for cid, ch in summary.channels.items():
            sch = summary.schemas.get(ch.schema_id)
            got = (ch.message_encoding, sch.name if sch else "", sch.encoding if sch else "")
            if CHANNELS.get(ch.topic) != got:
                fail(path, f"channel {ch.topic}: {got}")
            by_topic[ch.topic] = (cid, sch)
        if set(by_topic) != set(CHANNELS):
            fail(path, f"channels {sorted(by_topic)}")
        embedded = {}
        for topic, (_, sch) in by_topic.items():
            if sch is not None:
                s = json.loads(sch.data)
                jsonschema.Draft202012Validator.check_schema(s)
                embedded[topic] = jsonschema.Draft202012Validator(s)
        official = {
            topic: jsonschema.Draft202012Validator(foxglove[sch.name])
            for topic, (_, sch) in by_topic.items()
            if sch is not None and sch.name.startswith("foxglove.")
        }

        counts = Counter()
        tags = Counter()
        last_time = -1
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            counts[channel.id] += 1
            if message.log_time < last_time:
                fail(path, f"log time goes back at {channel.topic} #{counts[channel.id]}")
            last_time = message.log_time
            if channel.topic == "ites.step.v1":
                tags[message.data[:4].decode("ascii")] += 1
                continue
            doc = json.loads(message.data)
            errors = list(embedded[channel.topic].iter_errors(doc))
            if channel.topic in official:
                errors += list(official[channel.topic].iter_errors(doc))
                ts = doc["timestamp"] if channel.topic == "/ites/log" else doc["entities"][0]["timestamp"]
                if ts["sec"] * 10**9 + ts["nsec"] != message.log_time:
                    fail(path, f"{channel.topic}: timestamp {ts} is not the log time {message.log_time}")
            if errors:
                fail(path, f"{channel.topic} message #{counts[channel.id]}: {errors[0].message}")

        stats = summary.statistics
        if dict(counts) != dict(stats.channel_message_counts):
            fail(path, f"counts read {dict(counts)}, statistics {dict(stats.channel_message_counts)}")
        if sum(counts.values()) != stats.message_count:
            fail(path, "message count")
        n = lambda t: counts[by_topic[t][0]]
        # Per-step metrics: every step for a host's recording, those of the drawn episodes for
        # `ites train` (--record-steps drawn); every update and every episode end.
        steps_ok = n("/ites/step") == tags["STEP"] if kind == "host" else 0 < n("/ites/step") <= tags["STEP"]
        if not steps_ok or tags["UPDT"] != n("/ites/update") or tags["EPND"] != n("/ites/episode"):
            fail(path, f"binary {dict(tags)} against JSON {n('/ites/step')} steps, {n('/ites/update')} updates, "
                       f"{n('/ites/episode')} episodes")
        if tags["BEGN"] != tags["EPND"] or tags["BEGN"] == 0:
            fail(path, f"episodes: {dict(tags)}")
        if n("/ites/log") == 0 and kind != "host":
            fail(path, "no log messages")
        if kind == "scene" and n("/ites/scene") == 0:
            fail(path, "no scene messages")
        print(
            f"ok {path}: {meta['env']} (version {meta['env_version']}), {tags['STEP']} steps, {tags['UPDT']} updates, "
            f"{tags['EPND']} episodes, {n('/ites/scene')} scene and {n('/ites/log')} log messages"
            f"{', start checkpoint' if want_start else ''}; {len(official)} channels validated against Foxglove's schemas"
        )


def main():
    foxglove = json.load(open(sys.argv[1]))
    for name in ("foxglove.SceneUpdate", "foxglove.Log"):
        if name not in foxglove:
            fail(sys.argv[1], f"no {name}")
    if len(sys.argv) < 3:
        fail("-", "no recordings given")
    for arg in sys.argv[2:]:
        path, _, kind = arg.partition("=")
        check(path, kind or "run", foxglove)


if __name__ == "__main__":
    main()
