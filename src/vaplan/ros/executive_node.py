"""The vaplan executive as a ROS 1 node (thesis 4.1.18: the UI talks "over ROS topic and service
systems"; Sec. 2.2: the planner augments the robot's state machine).

* :class:`ActionModules` - the module provider: each (subtask, mode) is an ``actionlib`` action
  ``<namespace>/<subtask>/<mode>`` (a fixed step without subtask: ``<namespace>/<node>/fixed``) of
  type ``vaplan_msgs/ModuleAction``. Goal: task, node, subtask, mode (and the successors allowed,
  trial id, attempt); feedback: progress; result: ``result`` (success | retry | fault), the
  ``outcome`` taken (the successor reached) and its measured ``cost`` (seconds).
* :class:`RosOperator` - operator answers, A_L changes, proposal verdicts and hold / resume / stop
  arrive on topics (see :data:`TOPICS`).
* :class:`RosExecutive` - wires an :class:`~vaplan.runtime.Executive` to ROS: the state on
  ``/vaplan/state`` (latched ``vaplan_msgs/State``), every journal entry on ``/vaplan/events``
  (``vaplan_msgs/Event``), the recorder still writing the trial store. With ``requests=True`` it
  also takes *trial requests* on ``/vaplan/trial`` (:func:`parse_trial_request`: the plan and the
  trial's id, operator, condition, phase and index; the Study page of ``vaplan serve --study``
  sends them) and :meth:`RosExecutive.serve` runs them one at a time, in the order they came.

The policy decides (any :class:`~vaplan.runtime.policies.Policy`); the robot's modules are action
servers written by the user: :class:`vaplan.ros.modules.ModuleServer` and
``examples/ros_module_server.py``.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any

from vaplan.ros._debian import enable
from vaplan.ros.msgs import ros1_messages
from vaplan.runtime.operator import COMMANDS, OperatorInterface
from vaplan.runtime.outcomes import RETRY, Fault, Retry, Success

__all__ = ["ActionModules", "RosOperator", "RosExecutive", "TOPICS", "action_name", "parse_trial_request",
           "REQUEST_KEYS"]

#: Topic -> (ROS type, direction, meaning). Names are under the node's namespace (default ``/vaplan``).
TOPICS = {
    "state": ("vaplan_msgs/State", "out", "latched: status, trial, node, subtask, mode, level, plan, "
              "proposals, prompt"),
    "events": ("vaplan_msgs/Event", "out", "every journal entry: executions, trial begin/end, log kinds"),
    "command": ("std_msgs/String", "in", "hold | resume | stop"),
    "autonomy_level": ("std_msgs/Int32", "in", "a new A_L (VAP threshold, Alg. 2.1 step 4)"),
    "answer": ("std_msgs/String", "in", "a manual module's report: ok [successor|number] | retry | "
               "fault REASON"),
    "proposal_answer": ("std_msgs/Bool", "in", "approve (true) or decline (false) the pending proposal"),
    "trial": ("std_msgs/String", "in", "a trial request (JSON, parse_trial_request): trial_id, operator, "
              "condition, phase, trial_index, autonomous, level; only with requests=True"),
}

#: A trial request's keys (``trial_id`` and ``autonomous`` required).
REQUEST_KEYS = ("trial_id", "operator", "condition", "phase", "trial_index", "autonomous", "level")


def parse_trial_request(text: str, task) -> dict[str, Any]:
    """A trial request (the JSON text of a ``/vaplan/trial`` message), checked against ``task``.

    ``{"trial_id": ID, "operator": OP, "condition": C, "phase": P, "trial_index": K,
    "autonomous": [subtasks], "level": L}``: the trial runs the fixed plan ``autonomous`` (the
    task's other subtasks manual), recorded with the id, operator, condition and index (and ``level``,
    the ladder level the plan is, when given); ``phase`` is published with the request's event.

    Parameters
    ----------
    text : str
    task : Task
        The task the node runs.

    Returns
    -------
    dict
        The request with every key of :data:`REQUEST_KEYS` (None where not given).

    Raises
    ------
    vaplan.errors.InputError
        One line naming the key.

    Examples
    --------
    >>> import vaplan
    >>> from vaplan.testing import TOY_TASKS
    >>> t = vaplan.loads_task(TOY_TASKS["chain"])
    >>> parse_trial_request('{"trial_id": "op1-data-001", "autonomous": ["A"], "trial_index": 1}', t)["autonomous"]
    ['A']
    """
    from vaplan.errors import InputError

    try:
        doc = json.loads(text)
    except ValueError:
        raise InputError("a trial request must be a JSON object", place="trial") from None
    if not isinstance(doc, dict):
        raise InputError("a trial request must be a JSON object", place="trial")
    for k in doc:
        if k not in REQUEST_KEYS:
            raise InputError(f"unknown key (the keys are {', '.join(REQUEST_KEYS)})", place=f"trial.{k}")
    tid = doc.get("trial_id")
    if not isinstance(tid, str) or not tid.strip():
        raise InputError(f"must be a non-empty text, got {tid!r}", place="trial.trial_id")
    auto = doc.get("autonomous")
    if not isinstance(auto, list) or not all(isinstance(x, str) for x in auto):
        raise InputError(f"must be a list of subtasks, got {auto!r}", place="trial.autonomous")
    for x in auto:
        if x not in task.switchable:
            raise InputError(f"unknown subtask {x!r} (the task's are {', '.join(task.switchable)})",
                             place="trial.autonomous")
    for k in ("operator", "condition", "phase"):
        if doc.get(k) is not None and not isinstance(doc[k], str):
            raise InputError(f"must be a text, got {doc[k]!r}", place=f"trial.{k}")
    for k, low in (("trial_index", 1), ("level", 0)):
        v = doc.get(k)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < low):
            raise InputError(f"must be an integer >= {low}, got {v!r}", place=f"trial.{k}")
    return {k: doc.get(k) for k in REQUEST_KEYS}


def action_name(task, node: str, mode: str, namespace: str = "/vaplan/modules") -> str:
    """The action serving ``mode`` at ``node``: ``<namespace>/<subtask or node>/<mode>``."""
    sub = task.nodes[node].subtask
    return f"{namespace.rstrip('/')}/{sub or node}/{mode}"


class ActionModules:
    """Module provider whose modules are ``vaplan_msgs/ModuleAction`` action servers.

    Parameters
    ----------
    task : Task
    namespace : str
        Prefix of the action names.
    server_timeout : float
        How long a module waits for its action server before it reports a fault.
    progress : callable, optional
        ``progress(ctx, fraction, message)`` on every feedback (the node puts it in its state).
    manual : {"action", "operator"}
        ``operator``: manual modes are not actions but :func:`~vaplan.runtime.operator_module`
        (the operator reports on ``/vaplan/answer`` through :class:`RosOperator`).
    """

    def __init__(self, task, *, namespace: str = "/vaplan/modules", server_timeout: float = 10.0,
                 progress=None, manual: str = "action"):
        if manual not in ("action", "operator"):
            raise ValueError(f"manual must be 'action' or 'operator', got {manual!r}")
        self.manual = manual
        enable()
        ros1_messages()
        self.task = task
        self.namespace = namespace
        self.server_timeout = server_timeout
        self.progress = progress
        self._clients: dict[str, Any] = {}
        self._lock = threading.Lock()

    def client(self, name: str):
        from vaplan_msgs.msg import ModuleAction

        with self._lock:
            c = self._clients.get(name)
            if c is None:
                c = self._clients[name] = _client_class()(name, ModuleAction)
        return c

    def prepare(self) -> None:
        """Create the action clients of every (node, mode) now, so they connect in parallel."""
        for nid, n in self.task.nodes.items():
            for mode in n.modes:
                if not (mode == "manual" and self.manual == "operator"):
                    self.client(action_name(self.task, nid, mode, self.namespace))

    def module_for(self, node: str, mode: str):
        if mode == "manual" and self.manual == "operator":
            from vaplan.runtime.operator import operator_module

            return operator_module
        name = action_name(self.task, node, mode, self.namespace)

        def module(ctx):
            return self._run(name, ctx)

        module.__name__ = f"action:{name}"
        return module

    def _run(self, name: str, ctx) -> Any:
        import actionlib
        import rospy
        from vaplan_msgs.msg import ModuleGoal

        client = self.client(name)
        if not client.wait_for_server(rospy.Duration(self.server_timeout)):
            return Fault(f"no action server {name} within {self.server_timeout:g} s")
        goal = ModuleGoal(task=self.task.name, node=ctx.node, subtask=ctx.subtask or "", mode=ctx.mode,
                          successors=list(ctx.successors), trial_id=ctx.trial_id or "", attempt=ctx.attempt)

        def on_feedback(fb) -> None:
            if self.progress is not None:
                self.progress(ctx, float(fb.progress), fb.message)

        client.send_goal(goal, feedback_cb=on_feedback)
        ex = ctx.executive
        while not client.wait_for_result(rospy.Duration(0.02)):
            if ex is not None and ex.stopping:
                client.cancel_goal()
                client.wait_for_result(rospy.Duration(2.0))
                return Fault("stopped by operator")
            if rospy.is_shutdown():
                return Fault("ROS shut down")
        state = client.get_state()
        if state != actionlib.GoalStatus.SUCCEEDED:
            return Fault(f"action {name} ended {actionlib.GoalStatus.to_string(state).lower()}: "
                         f"{client.get_goal_status_text()}")
        res = client.get_result()
        if res.features:
            try:
                feats = json.loads(res.features)
            except ValueError:
                feats = None
            if isinstance(feats, dict):
                ctx.features.update(feats)
        dur = float(res.cost) if res.cost > 0 else None
        if res.result == "success":
            return Success(res.outcome, duration=dur)
        if res.result == "retry":
            return Retry(res.reason, dur)
        if res.result == "fault":
            return Fault(res.reason or "reported by the module", dur)
        return Fault(f"action {name} returned result {res.result!r}, not success, retry or fault")


_CLIENT: list[type] = []


def _client_class() -> type:
    """``SimpleActionClient`` that ignores late callbacks of its previous goal quietly (one client
    runs many goals in turn; actionlib logs each late status of the last one as an error)."""
    if not _CLIENT:
        import actionlib

        class Client(actionlib.SimpleActionClient):
            def _handle_transition(self, gh):
                if gh == self.gh:
                    super()._handle_transition(gh)

            def _handle_feedback(self, gh, feedback):
                if self.gh and gh == self.gh:
                    super()._handle_feedback(gh, feedback)

        _CLIENT.append(Client)
    return _CLIENT[0]


class RosOperator(OperatorInterface):
    """Operator answers from ROS topics (:data:`TOPICS`): the console or ``rostopic pub`` talks to it.

    ``on_prompt(prompt, successors)`` and ``on_proposal(proposals)`` let the node show what is asked.
    """

    def __init__(self, *, proposal_default_timeout: float | None = None):
        self.answers: queue.Queue[str] = queue.Queue()
        self.verdicts: queue.Queue[bool] = queue.Queue()
        self.commands: queue.Queue[str] = queue.Queue()
        self.level: int | None = None
        self._level_seen: int | None = None
        self.proposal_default_timeout = proposal_default_timeout
        self.on_prompt = None
        self.on_proposal = None

    # -- topic callbacks --
    def command_in(self, word: str) -> None:
        word = word.strip().lower()
        if word not in COMMANDS:
            return
        if self.on_command is not None:
            self.on_command(word)
        else:
            self.commands.put(word)

    def level_in(self, level: int) -> None:
        self.level = int(level)

    # -- OperatorInterface --
    def perform(self, ctx):
        succ = list(ctx.successors)
        where = ctx.subtask or ctx.node
        if self.on_prompt is not None:
            self.on_prompt(f"perform {where} at node {ctx.node}, then report", succ)
        try:
            while True:
                if ctx.executive is not None and ctx.executive.stopping:
                    return Fault("stopped by operator")
                try:
                    ans = self.answers.get(timeout=0.05)
                except queue.Empty:
                    continue
                word, _, rest = ans.strip().partition(" ")
                word, rest = word.lower(), rest.strip()
                if word in ("", "ok", "success", "done"):
                    if not rest and len(succ) == 1:
                        return Success(succ[0])
                    if rest.isdigit() and 1 <= int(rest) <= len(succ):
                        return Success(succ[int(rest) - 1])
                    if rest in succ:
                        return Success(rest)
                elif word == "retry":
                    return RETRY
                elif word == "fault":
                    return Fault(rest or "reported by operator")
        finally:
            if self.on_prompt is not None:
                self.on_prompt("", [])

    def autonomy_level(self, current, *, maximum, subtask=None):
        lv = self.level
        if lv is None or lv == self._level_seen:
            return None
        self._level_seen = lv
        return max(0, min(int(lv), int(maximum)))

    def propose(self, proposal, *, timeout):
        if self.on_proposal is not None:
            self.on_proposal([proposal.to_dict()])
        try:
            wait = timeout if timeout is not None else self.proposal_default_timeout
            return self.verdicts.get(timeout=wait)
        except queue.Empty:
            return None
        finally:
            if self.on_proposal is not None:
                self.on_proposal([])

    def poll(self):
        try:
            return self.commands.get_nowait()
        except queue.Empty:
            return None

    def wait_command(self, timeout):
        try:
            return self.commands.get(timeout=timeout or 0.05)
        except queue.Empty:
            return None


class _Publishing:
    """A recorder that also publishes every entry on ``/vaplan/events`` (then delegates)."""

    def __init__(self, inner, node: RosExecutive):
        self.inner, self.node = inner, node

    def begin_trial(self, trial: Mapping[str, Any]) -> None:
        self.inner.begin_trial(trial)
        self.node._trial_begins(trial)

    def add_event(self, event: Mapping[str, Any]) -> None:
        self.inner.add_event(event)
        self.node._event("execution", event)

    def end_trial(self, trial_id: str, **fields: Any) -> None:
        self.inner.end_trial(trial_id, **fields)
        self.node._event("trial-end", {"trial_id": trial_id, **fields})
        self.node._update(status=fields.get("status", "finished"), node="", subtask="", mode="")

    def log(self, trial_id, kind, payload, *, wall, mono) -> None:
        self.inner.log(trial_id, kind, payload, wall=wall, mono=mono)
        self.node._event(kind, {"trial_id": trial_id, **dict(payload)})
        if kind in ("hold", "resume"):
            self.node._update(status="holding" if kind == "hold" else "running")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and v != v:
        return None
    return v


class RosExecutive:
    """Run an :class:`~vaplan.runtime.Executive` as a ROS 1 node.

    Parameters
    ----------
    executive : Executive
        Its recorder is wrapped so every journal entry is also published; give it a
        :class:`RosOperator` (``executive.operator``) to take answers from the topics.
    namespace : str
        Where the topics live (default ``/vaplan``).

    Examples
    --------
    >>> from vaplan.ros.executive_node import ActionModules, RosExecutive, RosOperator  # doctest: +SKIP
    >>> op = RosOperator()                                                          # doctest: +SKIP
    >>> ex = Executive(task, VapPlus("optimal"), modules=ActionModules(task), operator=op,
    ...                recorder=open_recorder("trials.db"))                        # doctest: +SKIP
    >>> node = RosExecutive(ex)                                                    # doctest: +SKIP
    >>> node.run_trial(operator_id="ana")                                          # doctest: +SKIP
    """

    def __init__(self, executive, *, namespace: str = "/vaplan", requests: bool = False):
        enable()
        ros1_messages()
        import rospy
        from std_msgs.msg import Bool, Int32, String
        from vaplan_msgs.msg import Event, State

        self._rospy, self._Event, self._State = rospy, Event, State
        self.executive = executive
        self.ns = namespace.rstrip("/")
        self._lock = threading.Lock()
        self._seq = 0
        self.state: dict[str, Any] = {"task": executive.task.name, "status": "idle", "trial_id": "",
                                      "node": "", "subtask": "", "mode": "", "level": -1, "max_level": -1,
                                      "policy": executive.policy.name, "plan": list(executive.policy.plan),
                                      "proposals": [], "prompt": "", "successors": [], "progress": 0.0}
        self._state_pub = rospy.Publisher(f"{self.ns}/state", State, queue_size=10, latch=True)
        self._event_pub = rospy.Publisher(f"{self.ns}/events", Event, queue_size=1000)
        executive.recorder = _Publishing(executive.recorder, self)
        executive.add_observer(module_started=self._started)
        op = executive.operator
        self._subs = []
        if isinstance(op, RosOperator):
            op.on_prompt = lambda prompt, succ: self._update(prompt=prompt, successors=list(succ))
            op.on_proposal = lambda props: self._update(proposals=[json.dumps(p) for p in props])
            self._subs += [
                rospy.Subscriber(f"{self.ns}/command", String, lambda m: op.command_in(m.data)),
                rospy.Subscriber(f"{self.ns}/autonomy_level", Int32, lambda m: op.level_in(m.data)),
                rospy.Subscriber(f"{self.ns}/answer", String, lambda m: op.answers.put(m.data)),
                rospy.Subscriber(f"{self.ns}/proposal_answer", Bool, lambda m: op.verdicts.put(bool(m.data))),
            ]
        self._requests: queue.Queue[dict[str, Any]] = queue.Queue()
        self._requested: set[str] = set()
        if requests:
            self._subs.append(rospy.Subscriber(f"{self.ns}/trial", String, lambda m: self._request_in(m.data)))
        provider = executive.provider
        if isinstance(provider, ActionModules):
            provider.prepare()
            if provider.progress is None:
                provider.progress = lambda ctx, frac, msg: self._update(progress=frac)
        self._update()

    # -- state --
    def _update(self, **changes: Any) -> None:
        with self._lock:
            self.state.update(changes)
            s = dict(self.state)
        msg = self._State()
        msg.header.stamp = self._rospy.Time.now()
        for k, v in s.items():
            if hasattr(msg, k):
                setattr(msg, k, v)
        self._state_pub.publish(msg)

    def _levels(self) -> tuple[int, int]:
        pol = self.executive.policy
        lv = pol.level if pol.level is not None else -1
        mx = getattr(pol, "max_level", None)
        if mx is None:
            vap = getattr(pol, "_vap", None)
            mx = len(vap.ranking) if vap is not None else -1
        return int(lv), int(mx)

    def _started(self, ctx) -> None:
        lv, mx = self._levels()
        pol = self.executive.policy
        self._update(status="running", trial_id=ctx.trial_id or "", node=ctx.node, subtask=ctx.subtask or "",
                     mode=ctx.mode, level=lv, max_level=mx, plan=list(pol.plan), progress=0.0)

    def _trial_begins(self, trial: Mapping[str, Any]) -> None:
        lv, mx = self._levels()
        self._event("trial-begin", trial)
        self._update(status="running", trial_id=trial["trial_id"], level=lv, max_level=mx,
                     plan=list(self.executive.policy.plan))

    def _event(self, kind: str, row: Mapping[str, Any]) -> None:
        msg = self._Event()
        msg.header.stamp = self._rospy.Time.now()
        with self._lock:
            self._seq += 1
            msg.header.seq = self._seq
        msg.kind = kind
        for k in ("trial_id", "node", "subtask", "mode", "result", "next_node"):
            v = row.get(k)
            setattr(msg, k, "" if v is None else str(v))
        msg.json = json.dumps({k: _jsonable(v) for k, v in row.items()}, default=str)
        self._event_pub.publish(msg)

    # -- trial requests --
    def _request_in(self, text: str) -> None:
        from vaplan.errors import InputError

        try:
            req = parse_trial_request(text, self.executive.task)
        except InputError as exc:
            self._event("request-error", {"error": str(exc)})
            return
        with self._lock:
            if req["trial_id"] in self._requested:  # a sender repeats a request until it sees it begin
                return
            self._requested.add(req["trial_id"])
        self._requests.put(req)

    def serve(self, stop: threading.Event, *, limit: int | None = None, on_result=None) -> int:
        """Run the trial requests as they come (one at a time, in order) until ``stop`` is set or
        ``limit`` trials ran; how many ran. Each runs :class:`~vaplan.runtime.FixedPlan` of its
        ``autonomous`` subtasks; the ``request`` event (the request itself, its phase with it)
        comes before the trial's own events.

        Parameters
        ----------
        stop : threading.Event
        limit : int, optional
        on_result : callable, optional
            ``on_result(request, TrialResult)`` after each trial.

        Returns
        -------
        int
        """
        from vaplan.runtime import FixedPlan

        n = 0
        while not stop.is_set() and (limit is None or n < limit):
            try:
                req = self._requests.get(timeout=0.1)
            except queue.Empty:
                continue
            policy = FixedPlan(tuple(req["autonomous"]), level=req["level"])
            policy.bind(self.executive.task)
            self.executive.policy = policy
            self._event("request", req)
            r = self.run_trial(trial_id=req["trial_id"], operator_id=req["operator"], condition=req["condition"],
                               trial_index=req["trial_index"])
            n += 1
            if on_result is not None:
                on_result(req, r)
        return n

    # -- running --
    def run_trial(self, **kwargs: Any):
        """:meth:`Executive.run_trial`, with the state published as it goes."""
        return self.executive.run_trial(**kwargs)

    def wait_for_subscribers(self, timeout: float = 5.0, *, settle: float = 0.3) -> bool:
        """Wait until ``/vaplan/events`` or ``/vaplan/state`` has a subscriber (a bag recorder, the
        console), then ``settle`` seconds for latched operator input to arrive."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._event_pub.get_num_connections() > 0 or self._state_pub.get_num_connections() > 0:
                time.sleep(settle)
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        for s in self._subs:
            s.unregister()
        self._state_pub.unregister()
        self._event_pub.unregister()
