"""The one results.csv schema: every column written, read back and named from COLUMNS."""

import csv
import math

import pytest

from blurmeter.batch import COLUMNS, RESULTS_COLUMNS, ImageRecord, read_results, write_results


def _full_record(estimator="cepstrum") -> ImageRecord:
    # A value in every column, none of them a default, so a column dropped on either side shows.
    return ImageRecord(path="a dir/0.3/1.jpg", velocity=0.3, maq=12.5, valid_mape=0.9, valid_rope=0.8,
                       valid_maq=0.7, error="", reason="not measurable: marker ×2", marker_contrast=41.25,
                       measurable=False, marker_offset_px=-3.5, value=7.125, estimator=estimator,
                       reference_velocity=0.3012, reference_uncertainty=0.0021, marker_clutter=0.0625)


def test_the_file_columns_are_the_schemas_in_order():
    assert RESULTS_COLUMNS == tuple(c.name for c in COLUMNS)
    assert RESULTS_COLUMNS[:7] == ("path", "velocity", "maq", "valid_mape", "valid_rope", "valid_maq", "error")
    assert len(set(RESULTS_COLUMNS)) == len(RESULTS_COLUMNS)


@pytest.mark.parametrize("estimator", ["cepstrum", "maq"])
def test_every_column_round_trips(tmp_path, estimator):
    record = _full_record(estimator)
    write_results(tmp_path / "results.csv", [record])
    with open(tmp_path / "results.csv", newline="", encoding="utf-8") as fh:
        header, row = list(csv.reader(fh))
    assert tuple(header) == RESULTS_COLUMNS and len(row) == len(header)
    cells = dict(zip(header, row))
    assert cells["measurable"] == "no" and cells["estimator"] == estimator
    # The value column is the reading: the MAQ for maq, the estimator's value otherwise.
    assert float(cells["value"]) == (12.5 if estimator == "maq" else 7.125)
    back = read_results(tmp_path / "results.csv")[0]
    for c in COLUMNS:
        if c.name == "value":
            assert back.value == record.reading
        else:
            assert getattr(back, c.name) == getattr(record, c.name), c.name
    assert back.csv_row() == record.csv_row()
    assert not (tmp_path / "results.csv.tmp").exists()


def test_an_older_file_without_the_later_columns_reads_with_their_defaults(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text("path,velocity,maq,valid_mape,valid_rope,valid_maq,error\n"
                 "x.jpg,0.2,15.5,1,1,0.5,\n", encoding="utf-8")
    r = read_results(p)[0]
    assert r.value == 15.5 and r.estimator == "maq" and r.measurable is None
    assert math.isnan(r.reference_velocity) and math.isnan(r.marker_clutter) and r.reason == ""


def test_a_bad_flag_names_its_row_and_column(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("path,velocity,maq,measurable\nx.jpg,0.2,1,maybe\n", encoding="utf-8")
    with pytest.raises(ValueError, match=r"row 2: column 'measurable' must be yes or no, got 'maybe'"):
        read_results(p)
