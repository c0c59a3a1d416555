"""The trial-row columns have one owner, the model; the trial store and the runtime journal use it."""

import vaplan.data
import vaplan.data.schema
import vaplan.runtime
import vaplan.runtime.journal
from vaplan.model import ROW_COLUMNS, ROW_OPTIONAL, ROW_REQUIRED


def test_the_store_and_the_journal_use_the_models_columns():
    assert vaplan.data.schema.COLUMNS is ROW_COLUMNS and vaplan.data.COLUMNS is ROW_COLUMNS
    assert vaplan.data.schema.REQUIRED is ROW_REQUIRED and vaplan.data.schema.OPTIONAL is ROW_OPTIONAL
    assert vaplan.runtime.EVENT_COLUMNS is ROW_COLUMNS
    assert vaplan.runtime.journal.EVENT_COLUMNS is ROW_COLUMNS


def test_the_columns_in_order():
    assert ROW_COLUMNS == ROW_REQUIRED + ROW_OPTIONAL
    assert ROW_COLUMNS[:3] == ("trial_id", "operator", "condition")
    assert ROW_OPTIONAL == ("level", "plan", "features")
    assert len(set(ROW_COLUMNS)) == len(ROW_COLUMNS) == 14
