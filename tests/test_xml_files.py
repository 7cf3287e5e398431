"""The testbed's shipped protocol files are well-formed FlightGear PropertyList files."""

import xml.etree.ElementTree as ET

import pytest

from protocol import xml_path

NAMES = ["testbed-ctrls", "testbed-ctrls-ascii", "testbed-state", "testbed-state-ascii"]


@pytest.mark.parametrize("name", NAMES)
def test_shipped_protocol_file_is_a_generic_propertylist(name: str) -> None:
    root = ET.parse(xml_path(name)).getroot()
    assert root.tag == "PropertyList"
    direction = "input" if "ctrls" in name else "output"
    section = root.find(f"generic/{direction}")
    assert section is not None
    nodes = [c.findtext("node") for c in section.findall("chunk")]
    assert "/testbed/lockstep/seq" in nodes and "/testbed/lockstep/episode" in nodes
    assert len(nodes) == len(set(nodes))
