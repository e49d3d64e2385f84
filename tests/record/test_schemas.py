"""Every message of every channel conforms to the JSON schema the file itself carries for that channel.

A tiny validator (the subset of JSON Schema the channels use) keeps the check free of dependencies; when
the ``jsonschema`` package is installed the same messages are checked by it too.
"""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from console.record import channels as ch
from console.sim.samples import GROUPS

_TYPES = {
    "object": lambda v: isinstance(v, dict),
    "array": lambda v: isinstance(v, list),
    "string": lambda v: isinstance(v, str),
    "boolean": lambda v: isinstance(v, bool),
    "null": lambda v: v is None,
    "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
    "number": lambda v: isinstance(v, int | float) and not isinstance(v, bool),
}


def violations(value, schema: dict, path: str = "$") -> list[str]:
    """Where ``value`` breaks ``schema`` (type, properties, required, items, min/maxItems, enum, minimum)."""
    out: list[str] = []
    types = schema.get("type")
    if types is not None:
        types = [types] if isinstance(types, str) else types
        if not any(_TYPES[t](value) for t in types):
            return [f"{path}: {type(value).__name__} is not {'/'.join(types)}"]
    if "enum" in schema and value not in schema["enum"]:
        out.append(f"{path}: {value!r} not in {schema['enum']}")
    if "minimum" in schema and _TYPES["number"](value) and value < schema["minimum"]:
        out.append(f"{path}: {value} < {schema['minimum']}")
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                out.append(f"{path}: missing {key!r}")
        props = schema.get("properties", {})
        extra = schema.get("additionalProperties")
        for key, v in value.items():
            if key in props:
                out += violations(v, props[key], f"{path}.{key}")
            elif isinstance(extra, dict):
                out += violations(v, extra, f"{path}.{key}")
            elif extra is False:
                out.append(f"{path}: unexpected {key!r}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            out.append(f"{path}: {len(value)} items")
        if "items" in schema:
            for i, v in enumerate(value):
                out += violations(v, schema["items"], f"{path}[{i}]")
    return out


def messages_with_schemas(path):
    """(topic, schema name, schema, message) for every message, schemas taken from the file."""
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            yield channel.topic, schema.name, json.loads(schema.data), json.loads(message.data)


def test_the_validator_catches_what_it_should():
    s = ch.samples_schema()
    good = {"first_index": 0, "n": 1, **{g: [[0.0] * w] if w > 1 else [0.0] for g, w in GROUPS}}
    assert violations(good, s) == []
    assert violations({**good, "slave_position_m": [[0.0, 0.0]]}, s)  # a short vector
    assert violations({**good, "time_s": ["a"]}, s)
    assert violations({k: v for k, v in good.items() if k != "mode_code"}, s)
    assert violations({**good, "n": True}, s)  # booleans are not numbers in JSON


def test_every_channel_is_present_with_its_documented_schema(session):
    seen = {(topic, name) for topic, name, _, _ in messages_with_schemas(session.path)}
    expected = {(topic, schema["title"]) for topic, schema in ch.schemas().items()}
    assert expected <= seen


def test_every_message_conforms_to_its_channel_schema(session):
    count = 0
    for topic, _, schema, msg in messages_with_schemas(session.path):
        assert violations(msg, schema) == [], f"{topic}: {violations(msg, schema)[:3]}"
        count += 1
    assert count > 50


def test_the_same_messages_pass_a_full_json_schema_validator(session):
    jsonschema = pytest.importorskip("jsonschema")
    validators: dict[str, object] = {}
    for topic, _, schema, msg in messages_with_schemas(session.path):
        if topic not in validators:
            jsonschema.Draft202012Validator.check_schema(schema)
            validators[topic] = jsonschema.Draft202012Validator(schema)
        validators[topic].validate(msg)  # raises with the path on failure
    assert set(validators) == set(ch.schemas())
