"""The Foxglove layout config/foxglove/ehfdi.json (ehfdi/foxglove_layout.py): every message
path it shows exists in its topic's schema (the log's, which the live view serves too),
and the file is what the generator makes from the shipped config."""

import json
from collections.abc import Iterator
from typing import Any

import cantools
import pytest
from support import REPO

from ehfdi.foxglove_layout import LAYOUT_PATH, layout_text
from service.config import load_service_config
from service.model import THETA_NAMES
from service.recording import schemas

PATH_KEYS = ("value", "path", "topicPath")
"""The keys of a panel's config that hold a message path (plots, state transitions and
indicators; raw messages and tables show a whole topic)."""


def topic_schemas() -> dict[str, schemas.JsonSchema]:
    """Every topic a log can have: the fixed ones, the later ones, the decoded frames."""
    db = cantools.database.load_file(str(REPO / "dbc" / "ehfdi.dbc"))
    decoded = {schemas.DECODED_PREFIX + m.name: schemas.decoded_schema(db, m.name)
               for m in db.messages}
    return {**schemas.FIXED_TOPICS, **schemas.LATER_TOPICS, **decoded}


def message_paths(node: Any) -> Iterator[str]:
    if isinstance(node, dict):
        for key, value in node.items():
            if key in PATH_KEYS and isinstance(value, str):
                yield value
            else:
                yield from message_paths(value)
    elif isinstance(node, list):
        for item in node:
            yield from message_paths(item)


def resolve(path: str, topics: dict[str, schemas.JsonSchema]) -> schemas.JsonSchema:
    """The schema of the field ``path`` names (``/topic.field.field``); KeyError if none."""
    topic = max((t for t in topics if path == t or path.startswith(t + ".")), key=len,
                default=None)
    if topic is None:
        raise KeyError(f"{path}: no such topic")
    schema = topics[topic]
    for field in filter(None, path[len(topic):].split(".")):
        props = schema.get("properties", {})
        if field not in props:
            raise KeyError(f"{path}: {field!r} is not a field of {sorted(props)}")
        schema = props[field]
    return schema


def test_every_message_path_exists_in_its_topic_schema() -> None:
    layout = json.loads(LAYOUT_PATH.read_text())
    topics = topic_schemas()
    paths = list(message_paths(layout["configById"]))
    assert len(paths) >= 20
    for path in paths:
        schema = resolve(path, topics)
        if "." in path.removeprefix("/"):  # a field: plotted or shown as a state, a leaf
            assert schema.get("type") != "object", path


def test_the_panels_the_view_needs_are_there() -> None:
    layout = json.loads(LAYOUT_PATH.read_text())
    paths = set(message_paths(layout["configById"]))
    for channel in ("p1", "p2", "velocity"):
        assert {f"/service/sample.residuals.{channel}.residual",
                f"/service/sample.residuals.{channel}.threshold"} <= paths
    assert "/service/sample.z1_m" in paths
    assert "/service/sample.fault.isolated" in paths
    assert "/service/sample.fault.test_state" in paths
    assert schemas.TOPIC_ACTIVE_TEST in paths
    assert {f"/service/sample.theta.{n}" for n in THETA_NAMES} <= paths
    tabs = layout["configById"][layout["layout"]]["tabs"]
    assert [t["title"] for t in tabs] == ["Supervision", "Estimates", "Active tests"]


def test_a_path_that_is_not_in_the_schema_is_found() -> None:
    topics = topic_schemas()
    with pytest.raises(KeyError, match="residual_x"):
        resolve("/service/sample.residuals.p1.residual_x", topics)
    with pytest.raises(KeyError, match="no such topic"):
        resolve("/service/samples.z1_m", topics)
    assert resolve("/decoded/FAULT_STATUS.IsolatedFault", topics)["type"] == "number"


def test_the_file_is_what_the_generator_makes() -> None:
    assert LAYOUT_PATH.read_text() == layout_text(load_service_config()), \
        "regenerate: python -m ehfdi.foxglove_layout"
