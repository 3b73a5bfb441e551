"""The read policy of uavpose.io.table: malformed, duplicate, backwards rows; the 1 % rule."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from uavpose.errors import InputError
from uavpose.io.table import finish, parse_ns, read_table


def _imu_lines(n: int, start: int = 1_000_000_000_000) -> list[str]:
    return [f"{start + 5_000_000 * i},0.01,0.02,0.03,0.1,0.2,9.8" for i in range(n)]


def _write(tmp_path, lines, header="#timestamp [ns],w_x [rad s^-1],w_y,w_z,a_x,a_y,a_z"):
    p = tmp_path / "data.csv"
    p.write_text("\n".join(([header] if header else []) + lines) + "\n")
    return p


class TestParseNs:
    def test_exact_seconds(self):
        assert parse_ns("1403715273.262143", "s") == 1403715273262143000
        assert parse_ns("1.037359e-01", "s") == 103735900
        assert parse_ns("1403715311.3121430874", "s") == 1403715311312143087

    def test_ns_with_fraction_and_negative(self):
        assert parse_ns("1403715273262142976.000000", "ns") == 1403715273262142976
        assert parse_ns("-5", "ns") == -5

    @pytest.mark.parametrize("bad", ["nan", "inf", "abc", "1e40"])
    def test_bad(self, bad):
        with pytest.raises((ValueError, ArithmeticError)):
            parse_ns(bad, "s")

    @pytest.mark.parametrize("bad", ["1403636579e58555392", "-9e999999999"])
    def test_a_huge_exponent_in_ns_is_refused_before_it_is_made_an_int(self, bad):
        """One flipped byte of an EuRoC stamp (found by the readers' fuzz suite's byte flips): as an int
        it has 58 million digits, which took minutes to build (CI hung on it)."""
        with pytest.raises(ValueError, match="out of range"):
            parse_ns(bad, "ns")


class TestPolicy:
    def test_clean_file(self, tmp_path):
        tab = finish(read_table(_write(tmp_path, _imu_lines(50)), 7), "imu0")
        assert tab.report.as_dict() == {"rows": 50, "used": 50, "malformed": 0, "duplicate": 0,
                                        "backwards": 0, "gaps": 0, "first_problem": ""}
        assert tab.header[1] == "w_x" and tab.units[1] == "rad s^-1"
        assert tab.t_ns.dtype == np.int64 and tab.t_ns[1] - tab.t_ns[0] == 5_000_000

    def test_skips_few_bad_rows_and_counts(self, tmp_path, caplog):
        lines = _imu_lines(400)
        lines[10] = lines[10].replace("0.02", "nan")  # NaN -> malformed
        lines[20] = "garbage,row"  # wrong field count
        lines[30] = lines[29]  # duplicate stamp
        lines[40] = lines[5].replace("0.01", "0.5")  # a stamp seen before -> duplicate
        lines[50], lines[51] = lines[51], lines[50]  # two rows swapped -> one backwards
        with caplog.at_level(logging.WARNING):
            tab = finish(read_table(_write(tmp_path, lines), 7), "imu0")
        r = tab.report
        assert (r.rows, r.malformed, r.duplicate, r.backwards, r.used) == (400, 2, 2, 1, 395)
        assert r.used + r.malformed + r.duplicate + r.backwards == r.rows
        assert "line 12" in r.first_problem  # header is line 1, row 10 is line 12
        assert (np.diff(tab.t_ns) > 0).all()
        assert "malformed" in caplog.text

    def test_one_corrupt_stamp_costs_one_row(self, tmp_path):
        lines = _imu_lines(300)
        lines[100] = "9" + lines[100]  # a far-future stamp
        tab = finish(read_table(_write(tmp_path, lines), 7), "imu0")
        assert tab.report.backwards == 1 and tab.report.used == 299

    def test_too_many_bad_rows_is_error_naming_file_and_line(self, tmp_path):
        lines = _imu_lines(100)
        lines[7] = lines[7].replace("9.8", "x")
        lines[8] = lines[8].replace("9.8", "inf")
        p = _write(tmp_path, lines)
        with pytest.raises(InputError, match=r"data\.csv.*2 of 100 rows.*line 9"):
            finish(read_table(p, 7), "imu0")

    def test_shuffled_file_is_error(self, tmp_path):
        lines = _imu_lines(200)
        np.random.default_rng(1).shuffle(lines)
        with pytest.raises(InputError, match="rows unusable"):
            finish(read_table(_write(tmp_path, lines), 7), "imu0")

    def test_empty_and_missing(self, tmp_path):
        with pytest.raises(InputError, match="no data rows"):
            finish(read_table(_write(tmp_path, []), 7), "imu0")
        with pytest.raises(InputError, match="cannot read"):
            read_table(tmp_path / "nope.csv", 7)

    def test_headerless_text_first_line_and_crlf(self, tmp_path):
        p = tmp_path / "x.csv"
        p.write_bytes(("timestamp,a\r\n" + "\r\n".join(f"{i},{i * 0.5}" for i in range(1, 6)) + "\r\n").encode())
        tab = finish(read_table(p, 2), "x")
        assert tab.report.rows == 5 and tab.header == ["timestamp", "a"]
        np.testing.assert_array_equal(tab.values[:, 0], [0.5, 1.0, 1.5, 2.0, 2.5])

    def test_nan_allowed_column(self, tmp_path):
        p = tmp_path / "r.csv"
        p.write_text("#timestamp [ns],range [m]\n1,0.5\n2,nan\n3,inf\n")
        tab = finish(read_table(p, 2, nan_ok=(0,)), "range0")
        assert tab.report.used == 3 and np.isnan(tab.values[1:, 0]).all()

    def test_binary_bytes_only_spoil_their_row(self, tmp_path):
        p = _write(tmp_path, _imu_lines(300))
        data = bytearray(p.read_bytes())
        data[200] = 0xFF
        p.write_bytes(bytes(data))
        tab = finish(read_table(p, 7), "imu0")
        assert tab.report.malformed == 1


class TestAllRowsAtOnce:
    """read_table parses rows that all have the same width in one numpy call, and plain decimal
    stamps with integers: the same table as row by row (which a single odd row falls back to)."""

    STAMPS = ["1403715276.762142976", "1403715276.8", "1403715277", "1403715277.000000001", "1403715277.5e0",
              "1403715278.1234567891", "1403715279.25"]

    def _tum(self, tmp_path, name, extra=()):
        rows = [f"{s} {i * 0.5} -1e-3 2 0 0 0 1" for i, s in enumerate(self.STAMPS)] + list(extra)
        p = tmp_path / name
        p.write_text("# t x y z qx qy qz qw\n" + "\n".join(rows) + "\n")
        return p

    def test_same_stamps_and_values_as_row_by_row(self, tmp_path):
        fast = read_table(self._tum(tmp_path, "a.txt"), 8, sep=None, time_unit="s")
        slow = read_table(self._tum(tmp_path, "b.txt", ["1403715280 1 2 3 0 0 0"]), (7, 8), sep=None, time_unit="s")
        assert fast.t_ns.tolist() == [parse_ns(s, "s") for s in self.STAMPS]
        n = len(self.STAMPS)
        assert slow.t_ns[:n].tolist() == fast.t_ns.tolist()
        np.testing.assert_array_equal(slow.values[:n], fast.values)
        assert fast.line_no.tolist() == list(range(2, n + 2)) and fast.report.malformed == 0

    def test_a_bad_row_still_counted(self, tmp_path):
        tab = read_table(self._tum(tmp_path, "c.txt", ["1403715280 1 2 nan 0 0 0 1"]), 8, sep=None, time_unit="s")
        assert tab.report.malformed == 1 and len(tab.t_ns) == len(self.STAMPS)
