"""The Fig. 4.13 configuration file parser."""

from pathlib import Path

import pytest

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
    text = SERIAL + "".join(
        f"<PERIP>\n<PERIP_NAME>block_{i}\n<NUM_READINGS>14\n<DATA_TYPES>2,2,2,2,2,2,2,0,0,0,0,0,0,2\n"
        for i in range(1, 5)
    )
    cfg = parse_config(text)
    assert [d.name for d in cfg.peripherals] == ["block_1", "block_2", "block_3", "block_4"]
    assert sum(d.number_members for d in cfg.peripherals) == 56  # thesis 4.1.13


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


PERIP = "<PERIP>\n<PERIP_NAME>b\n<NUM_READINGS>{}\n<DATA_TYPES>2\n"
CONTROL = "<CONTROL>\n<DEVICE_NAME>r\n<NUM_PARAMETERS>{}\n<DATA_TYPES>2\n"


@pytest.mark.parametrize("digits", [11, 4301, 5000])
@pytest.mark.parametrize("text, line, key", [
    ("<SERIAL>\n<COM>/dev/x\n<BAUD>{}\n", 3, "<BAUD>"),
    (SERIAL + PERIP, 6, "<NUM_READINGS>"),
    (SERIAL + CONTROL, 6, "<NUM_PARAMETERS>"),
])
def test_integers_of_any_length_are_one_short_error(text, line, key, digits):
    value = "9" * digits
    with pytest.raises(InputError) as info:
        parse_config(text.format(value), source="robot.cfg")
    msg = str(info.value)
    assert msg.startswith(f"robot.cfg: line {line}: {key} must be") and "\n" not in msg, msg
    assert len(msg) < 200, msg  # the value is shown cut, not echoed whole


def test_leading_zeros_and_the_largest_values_still_parse():
    cfg = parse_config(f"<SERIAL>\n<COM>/dev/x\n<BAUD>{'0' * 5000}{2**31 - 1}\n" + PERIP.format("0032").replace(
        "<DATA_TYPES>2", "<DATA_TYPES>" + ",".join("2" * 32)))
    assert cfg.serial.baud == 2**31 - 1 and len(cfg.peripherals[0].data_types) == 32


def test_the_cli_says_one_line_for_a_huge_count(tmp_path, capsys):
    from vaplan.cli import main

    p = tmp_path / "robot.cfg"
    p.write_text(SERIAL + PERIP.format("1" * 5000))
    assert main(["rosfuse", "send", str(p), "--control", "x", "1"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith(f"vaplan: error: {p}: line 6: <NUM_READINGS> must be"), err
