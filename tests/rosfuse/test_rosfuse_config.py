"""The Fig. 4.13 configuration file parser."""

from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vaplan.errors import InputError
from vaplan.rosfuse.config import load_config, parse_config

HERE = Path(__file__).resolve().parent
SERIAL = "<SERIAL>\n<COM>/dev/x\n<BAUD>9600\n"


def test_figure_4_13_parses():
    cfg = load_config(HERE / "fig413.cfg")
    assert cfg.serial.port == "/dev/ttyACM0" and cfg.serial.baud == 115200
    (relays,) = cfg.controls
    assert relays.name == "relays" and relays.data_types == (2, 2, 2) and relays.kind == "control"
    (block,) = cfg.peripherals
    assert block.name == "block_1" and block.number_members == 14
    assert block.data_types == (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2)
    assert block.units[10:] == ("accx", "accy", "accz", "temperature") and len(block.units) == 14


def test_four_blocks_of_fourteen():
    """Thesis 4.1.13: four sensor blocks of 14 readings, 56 in all. Each block here has its own layout
    (Fig. 4.13's types rotated), so a block that took another's types, or types read as anything but
    the integer codes, shows."""
    thesis = (2, 2, 2, 2, 2, 2, 2, 0, 0, 0, 0, 0, 0, 2)
    layouts = {f"block_{i}": thesis[i:] + thesis[:i] for i in range(1, 5)}
    text = SERIAL + "".join(
        f"<PERIP>\n<PERIP_NAME>{name}\n<NUM_READINGS>14\n<DATA_TYPES>{','.join(map(str, types))}\n"
        for name, types in layouts.items()
    )
    cfg = parse_config(text)
    assert [d.name for d in cfg.peripherals] == list(layouts) and cfg.controls == ()
    for d in cfg.peripherals:
        assert d.kind == "peripheral" and d.number_members == 14
        assert d.data_types == layouts[d.name] and all(type(t) is int for t in d.data_types), d
    assert sum(d.number_members for d in cfg.peripherals) == 56


def test_tags_with_space_and_continued_types():
    cfg = parse_config(SERIAL + "<CONTROL>\n  <DEVICE_NAME> lamp\n <NUM_PARAMETERS> 3\n <DATA_TYPES>0,\n 1\n 2\n")
    assert cfg.controls[0].data_types == (0, 1, 2)


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("<SERIAL>\n<COM>/dev/x\n", 1, "lacks <BAUD>"),
        (SERIAL + "<CONTROL>\n<DEVICE_NAME>r\n<NUM_PARAMETERS>2\n<DATA_TYPES>2,2,2\n", 7, "lists 3 types"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>2\n<DATA_TYPES>2,3\n", 7, "0 (float), 1 (string) or 2"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>x\n<DATA_TYPES>2\n", 6, "integer from 1 to 32"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>33\n<DATA_TYPES>2\n", 6, "integer from 1 to 32"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>bad-name\n<NUM_READINGS>1\n<DATA_TYPES>2\n", 5, "must match"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\n<UNITS>a,b\n", 8, "2 units"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n", 4, "lacks <DATA_TYPES>"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\n<COLOR>red\n", 8, "unknown tag <COLOR>"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<PERIP_NAME>c\n", 6, "given twice"),
        ("<COM>/dev/x\n", 1, "outside a section"),
        ("stray text\n", 1, "outside any tag"),
        ("# c\n<SERIAL> now\n", 2, "takes no value"),
        ("<SERIAL\n", 1, "cannot read tag"),
        ("<SERIAL>\n<COM>/dev/x\n<BAUD>fast\n", 3, "positive integer"),
        ("<SERIAL>\n<COM>/dev/x\n<BAUD>2147483648\n", 3, "of at most 2147483647, got '2147483648'"),
        ("<SERIAL>\n<COM>/dev/x\n<BAUD>0\n", 3, "positive integer"),
        ("<SERIAL>\n<COM>/dev/\x00x\n<BAUD>9600\n", 2, "control character U+0000"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\x1b[2J\n", 7, "control character U+001B"),
        ("<SERIAL>\r\n<COM>/dev/x\x0b<BAUD>9600\n", 2, "control character U+000B"),
        ("<SERIAL>\n<COM>/dev/x\u2028<BAUD>9600\n", 2, "control character U+2028"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>3\n<DATA_TYPES>2,2,2\n<UNITS>r,r,r_1\n", 8,
         "members 1 and 2 the same name 'r_1'"),
        (SERIAL + SERIAL, 4, "second <SERIAL>"),
        ("<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\n", 1, "no <SERIAL>"),
        (
            SERIAL + "<CONTROL>\n<DEVICE_NAME>b\n<NUM_PARAMETERS>1\n<DATA_TYPES>2\n"
            "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\n",
            9,
            "already declared on line 5",
        ),
    ],
)
def test_errors_name_file_and_line(text, line, words):
    with pytest.raises(InputError) as info:
        parse_config(text, source="robot.cfg")
    msg = str(info.value)
    assert msg.startswith(f"robot.cfg: line {line}: "), msg
    assert words in msg


def test_unreadable_and_non_utf8(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        load_config(tmp_path / "missing.cfg")
    p = tmp_path / "bad.cfg"
    p.write_bytes(b"<SERIAL>\n<COM>/dev/\xff\n")
    with pytest.raises(InputError, match=r"bad.cfg: line 2: not valid UTF-8"):
        load_config(p)


HUGE = "9" * 5000


@pytest.mark.parametrize(
    "text, line, words",
    [
        ("<SERIAL>\n<COM>/dev/x\n<BAUD>" + HUGE + "\n", 3, "<BAUD> must be a positive integer"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>" + HUGE + "\n<DATA_TYPES>2\n", 6,
         "<NUM_READINGS> must be an integer from 1 to 32"),
        (SERIAL + "<CONTROL>\n<DEVICE_NAME>b\n<NUM_PARAMETERS>" + HUGE + "\n<DATA_TYPES>2\n", 6,
         "<NUM_PARAMETERS> must be an integer from 1 to 32"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>" + HUGE + "\n", 7,
         "<DATA_TYPES> entries must be"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>" + "b" * 5000 + "\n<NUM_READINGS>1\n<DATA_TYPES>2\n", 5, "must match"),
        (SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>1\n<DATA_TYPES>2\n<UNITS>\n" + "u,\n" * 5000, 8,
         "<UNITS> lists 5001 units"),
    ],
)
def test_numbers_and_values_of_any_length_are_one_line_errors(text, line, words):
    with pytest.raises(InputError) as info:
        parse_config(text, source="robot.cfg")
    msg = str(info.value)
    assert msg.startswith(f"robot.cfg: line {line}: ") and words in msg, msg[:300]
    assert "\n" not in msg and len(msg) < 300  # the value is cut, not echoed whole


def test_leading_zeros_are_the_number_they_write():
    cfg = parse_config("<SERIAL>\n<COM>/dev/x\n<BAUD>" + "0" * 5000 + "9600\n")
    assert cfg.serial.baud == 9600


def test_line_numbers_count_newlines_only():
    # form feed and friends are refused (above); a CR before the LF is part of the line end
    cfg = parse_config("# a\r\n<SERIAL>\r\n<COM>/dev/x\r\n<BAUD>9600\r\n")
    assert cfg.serial.port == "/dev/x"
    with pytest.raises(InputError, match=r"^c: line 4: <BAUD>"):
        parse_config("# a\r\n<SERIAL>\r\n<COM>/dev/x\r\n<BAUD>x\r\n", source="c")


_TOKENS = ["<SERIAL>", "<CONTROL>", "<PERIP>", "<COM>", "<BAUD>", "<DEVICE_NAME>", "<NUM_PARAMETERS>",
           "<PERIP_NAME>", "<NUM_READINGS>", "<DATA_TYPES>", "<UNITS>", "<", ">", "#", ",", " ", "\t", "\n",
           "\r\n", "0", "1", "2", "3", "32", "33", "-1", "115200", HUGE, "0" * 4400 + "7", "/dev/x", "b_1", "relays",
           "bool", "r,r", "\x00", "\x1b", "\u2028", "\x85", "\ud800", "é", "\\"]


_VALUES = ["1", "3", "14", "32", "33", "0", "-1", "115200", "2147483648", HUGE, "0" * 4400 + "7", "1e3", "x",
           "2,2,2", "0,1,2", "2,2", "0,1,2,2", "/dev/x", "b_1", "relays", "a,b,c", "r,r,r_0", "bool,bool,bool", "",
           "\u0661", "\x00", "é", "a" * 40]
_REQUIRED = {"SERIAL": ["COM", "BAUD"], "CONTROL": ["DEVICE_NAME", "NUM_PARAMETERS", "DATA_TYPES"],
             "PERIP": ["PERIP_NAME", "NUM_READINGS", "DATA_TYPES"]}


@st.composite
def structured_configs(draw) -> str:
    """Sections holding their required keys (mostly), optional and unknown ones, with values from
    valid, hostile and huge ones: the parser gets past the structure to the values."""
    kinds = ["SERIAL"] + draw(st.lists(st.sampled_from(["CONTROL", "PERIP", "SERIAL"]), max_size=3))
    lines = []
    for kind in kinds:
        keys = [k for k in _REQUIRED[kind] if draw(st.integers(0, 19))]  # now and then one is missing
        if kind != "SERIAL":
            keys += draw(st.lists(st.sampled_from(["UNITS", "NAMES"]), unique=True))
        if draw(st.integers(0, 19)) == 0:
            keys.append("COLOR")
        lines.append(f"<{kind}>")
        for key in draw(st.permutations(keys)):
            text = st.text(st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=5)
            lines.append(f"<{key}>" + draw(st.one_of(st.sampled_from(_VALUES), text)))
            if draw(st.integers(0, 4)) == 0:
                lines.append(draw(st.sampled_from(_VALUES)).lstrip("<#") or "x")  # a continuation line
    return "\n".join(lines) + "\n"


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.lists(st.one_of(st.sampled_from(_TOKENS), st.text(max_size=6)), max_size=60).map("".join),
                 structured_configs()))
def test_any_text_parses_or_is_one_input_error(text):
    try:
        cfg = parse_config(text, source="f.cfg")
    except InputError as exc:
        msg = str(exc)
        assert msg.startswith("f.cfg: line ") and "\n" not in msg and len(msg) < 400, msg[:400]
    else:
        assert 1 <= cfg.serial.baud <= 2**31 - 1
        for d in (*cfg.controls, *cfg.peripherals):
            assert 1 <= d.number_members <= 32 and len(set(d.member_names)) == d.number_members


def test_cli_refuses_hostile_counts_in_one_line(tmp_path):
    import subprocess
    import sys

    texts = {"BAUD": "<SERIAL>\n<COM>/dev/x\n<BAUD>" + HUGE + "\n",
             "NUM_READINGS": SERIAL + "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>" + HUGE + "\n<DATA_TYPES>2\n",
             "NUM_PARAMETERS": SERIAL + "<CONTROL>\n<DEVICE_NAME>b\n<NUM_PARAMETERS>" + HUGE + "\n<DATA_TYPES>2\n"}
    for (key, text), action in zip(texts.items(), (["echo"], ["fake-device"], ["send", "--control", "b", "1"]),
                                   strict=True):
        path = tmp_path / f"{key}.cfg"
        path.write_text(text)
        res = subprocess.run([sys.executable, "-m", "vaplan", "rosfuse", action[0], str(path), *action[1:]],
                             capture_output=True, text=True, timeout=60)
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-2000:]
        assert res.stderr.count("\n") == 1 and f"{key}.cfg: line " in res.stderr and f"<{key}>" in res.stderr
