"""The operator and planning console in the browser: ``vaplan serve``.

Pages: **Plan** (level table in the thesis' Table 5.2 layout, cost curve with the optimal level and
the global optimum, what-if sliders that re-plan live, the plan as JSON, the "why" of each cell),
**Run** (drive the runtime executive: start / hold / resume / stop, the AUTONOMOUS / MANUAL
indicator of Sec. 4.1.18, the A_L slider of Alg. 2.1, manual prompts, the live event log) and
**Data** (trials, fitted parameters with intervals, per-operator plans, predicted vs measured in
the Table 6.3 layout). See ``docs/console.md``.

Python::

    from vaplan.web import create_app, serve
    app = create_app(tasks=["examples/disinfection.yaml"], demo=True)   # any ASGI server
    serve(host="127.0.0.1", port=8000, demo=True)                        # what `vaplan serve` runs
"""

from vaplan.runtime import OperatorLevel, SimRobot
from vaplan.web.app import (
    DEFAULT_MAX_UPLOAD,
    Console,
    create_app,
    demo_tasks,
    serve,
    start_in_thread,
)
from vaplan.web.hub import Hub
from vaplan.web.operator_desk import BrowserOperator
from vaplan.web.run_controller import RunController
from vaplan.web.security import check_bind, encode_subprotocol, is_loopback

__all__ = [
    "create_app", "serve", "start_in_thread", "Console", "DEFAULT_MAX_UPLOAD", "demo_tasks",
    "BrowserOperator", "Hub", "OperatorLevel", "RunController", "SimRobot",
    "check_bind", "encode_subprotocol", "is_loopback",
]
