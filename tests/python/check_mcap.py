#!/usr/bin/env python3
"""Decodes every message of a feasibleflow scene set with the `mcap` package and validates it
against its channel's JSON Schema (`jsonschema`).

Usage: check_mcap.py SET.mcap [EXPECTED_SAMPLES]
Prints one summary line; exits 1 on the first message that fails, naming it.
Exit status 3 means the `mcap` or `jsonschema` module is missing (the Rust test then skips).
"""

import json
import sys

try:
    import jsonschema
    from mcap.reader import make_reader
except ImportError as e:  # the caller decides whether that is a skip
    print(f"missing python module: {e.name}", file=sys.stderr)
    sys.exit(3)


def main() -> int:
    if len(sys.argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    path = sys.argv[1]
    expected = int(sys.argv[2]) if len(sys.argv) == 3 else None
    validators = {}
    counts = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages():
            if schema is None or schema.encoding != "jsonschema" or channel.message_encoding != "json":
                print(f"{channel.topic}: not a JSON channel with a JSON Schema", file=sys.stderr)
                return 1
            if schema.id not in validators:
                doc = json.loads(schema.data)
                cls = jsonschema.validators.validator_for(doc)
                cls.check_schema(doc)
                validators[schema.id] = cls(doc)
            try:
                data = json.loads(message.data)
            except ValueError as e:
                print(f"{channel.topic} message {message.sequence}: not JSON ({e})", file=sys.stderr)
                return 1
            errors = sorted(validators[schema.id].iter_errors(data), key=lambda e: list(e.path))
            if errors:
                e = errors[0]
                where = "/".join(str(p) for p in e.path)
                print(f"{channel.topic} message {message.sequence}: {where}: {e.message}", file=sys.stderr)
                return 1
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    samples = counts.get("/feasibleflow/sample", 0)
    if expected is not None and samples != expected:
        print(f"expected {expected} samples, found {samples}", file=sys.stderr)
        return 1
    print("ok: " + ", ".join(f"{t}={n}" for t, n in sorted(counts.items())))
    return 0


if __name__ == "__main__":
    sys.exit(main())
