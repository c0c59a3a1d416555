"""Running the thesis' study with people: a protocol, its schedule, the session state, the pilot and
the report (``vaplan study``, docs/study.md).

- :mod:`~vaplan.study.protocol` - ``study.yaml`` (``vaplan-study/1``): :class:`Protocol`,
  :func:`load_protocol`, :func:`make_protocol`, :func:`data_plans`;
- :mod:`~vaplan.study.schedule` - counterbalancing (:func:`balanced_latin_square`) and every
  operator's :class:`Slot` s;
- :mod:`~vaplan.study.session` - :class:`Study`: the ledger of attempts, answers and consents,
  what comes next, the fit between phases;
- :mod:`~vaplan.study.run` - :func:`run_slot` and :func:`pilot`;
- :mod:`~vaplan.study.questionnaires` - NASA-TLX (raw TLX) and the protocol's Likert items;
- :mod:`~vaplan.study.report` - :func:`write_report`: report.html, trials.csv/.parquet, trials.md.
"""

from vaplan.study.protocol import (
    FORMAT,
    Phase,
    Protocol,
    data_plans,
    dump_protocol,
    load_protocol,
    make_protocol,
    parse_protocol,
    write_protocol,
)
from vaplan.study.questionnaires import TLX_SUBSCALES, raw_tlx
from vaplan.study.schedule import Slot, balanced_latin_square, phase_order, schedule
from vaplan.study.session import NextTrial, Study, open_study

__all__ = ["FORMAT", "Phase", "Protocol", "data_plans", "dump_protocol", "load_protocol", "make_protocol",
           "parse_protocol", "write_protocol", "TLX_SUBSCALES", "raw_tlx", "Slot", "balanced_latin_square",
           "phase_order", "schedule", "NextTrial", "Study", "open_study"]
