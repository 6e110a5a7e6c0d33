"""The shared test-vector reader (docs/protocol.md §14)."""

import pytest

from blurmeter.rig.vectors import decode_escapes, load_vectors


def test_blocks_steps_and_expectations(tmp_path):
    p = tmp_path / "v.txt"
    p.write_text("# comment\n> PING\n< OK,PING\n\n>e AB\\x00\\r\\n\n<~ ERR,\\d+,.*\n< OK,X\n")
    blocks = load_vectors(p)
    assert len(blocks) == 2
    (ping,), (raw,) = blocks
    assert ping.request == b"PING\n" and ping.text == "PING" and ping.expects == [("exact", "OK,PING")]
    assert raw.request == b"AB\x00\r\n" and raw.text is None and raw.line_no == 5
    assert raw.expects == [("regex", r"ERR,\d+,.*"), ("exact", "OK,X")]


def test_escapes():
    assert decode_escapes(r"a\\b\t\xff") == b"a\\b\t\xff"


def test_unknown_line_names_its_number(tmp_path):
    p = tmp_path / "v.txt"
    p.write_text("> PING\nOK,PING\n")
    with pytest.raises(ValueError, match=":2:"):
        load_vectors(p)
