"""The console on a running ROS 1 executive (``vaplan serve --ros1``, thesis 4.1.18: the interface
talks to the robot "over ROS topic and service systems").

:class:`RosLink` is a rospy node inside the console's process: it keeps the latest latched
``/vaplan/state`` and the recent ``/vaplan/events`` of a :class:`vaplan.ros.executive_node.RosExecutive`
(``vaplan ros executive``) and publishes the operator's input on its topics (``/vaplan/command``,
``/vaplan/autonomy_level``, ``/vaplan/answer``, ``/vaplan/proposal_answer``; the Study page's trial
requests on ``/vaplan/trial``). :func:`router` serves
it under :data:`ROS_PREFIX`, inside the console's token guard:

========================  ==================================================================
``GET  /ros/``            a small page: state, prompt, proposals, hold / resume / stop, A_L
``GET  /ros/state``       the executive's state (the ``vaplan_msgs/State`` fields) + ``connected``
``GET  /ros/events``      the last events (``?after=SEQ``: only newer ones)
``POST /ros/command``     ``{"command": "hold" | "resume" | "stop"}``
``POST /ros/level``       ``{"level": A_L}``
``POST /ros/answer``      ``{"answer": "ok [successor|number]" | "retry" | "fault REASON"}``
``POST /ros/proposal``    ``{"approve": true | false}``
========================  ==================================================================
"""

import collections
import json
import threading
from typing import Any

from vaplan._checks import check_choice, check_int, reject
from vaplan.errors import InputError, require
from vaplan.runtime.operator import COMMANDS

__all__ = ["ROS_PREFIX", "RosLink", "router"]

ROS_PREFIX = "/ros"
_STATE_FIELDS = ("task", "status", "trial_id", "node", "subtask", "mode", "level", "max_level", "policy", "plan",
                 "proposals", "prompt", "successors", "progress")


class RosLink:
    """The console's ROS 1 node: state and events in, operator input out (see the module docstring)."""

    def __init__(self, *, namespace: str = "/vaplan", keep: int = 500, node: str = "vaplan_console"):
        self.ns = namespace.rstrip("/")
        self._lock = threading.Lock()
        self.state: dict[str, Any] = {}
        self.events: collections.deque = collections.deque(maxlen=keep)
        self._seq = 0
        self.up = False
        self._ready = threading.Thread(target=self._start, args=(node,), daemon=True)
        self._ready.start()

    def _start(self, node: str) -> None:
        from vaplan.ros.ros1 import init_node

        init_node(node)
        import rospy
        from std_msgs.msg import Bool, Int32, String
        from vaplan_msgs.msg import Event, State

        self._pubs = {
            "command": rospy.Publisher(f"{self.ns}/command", String, queue_size=10),
            "autonomy_level": rospy.Publisher(f"{self.ns}/autonomy_level", Int32, queue_size=1, latch=True),
            "answer": rospy.Publisher(f"{self.ns}/answer", String, queue_size=10),
            "proposal_answer": rospy.Publisher(f"{self.ns}/proposal_answer", Bool, queue_size=10),
            "trial": rospy.Publisher(f"{self.ns}/trial", String, queue_size=10),
        }
        self._types = {"command": String, "autonomy_level": Int32, "answer": String, "proposal_answer": Bool,
                       "trial": String}
        rospy.Subscriber(f"{self.ns}/state", State, self._on_state, queue_size=10)
        rospy.Subscriber(f"{self.ns}/events", Event, self._on_event, queue_size=1000)
        self.up = True

    def _on_state(self, msg: Any) -> None:
        s = {k: getattr(msg, k) for k in _STATE_FIELDS}
        s["plan"], s["successors"] = list(s["plan"]), list(s["successors"])
        s["proposals"] = [json.loads(p) for p in msg.proposals]
        s["stamp"] = msg.header.stamp.to_sec()  # the executive's clock, as the events' stamps
        with self._lock:
            self.state = s

    def _on_event(self, msg: Any) -> None:
        with self._lock:
            self._seq += 1
            self.events.append({"seq": self._seq, "kind": msg.kind, "stamp": msg.header.stamp.to_sec(),
                                "row": json.loads(msg.json) if msg.json else {}})

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return {**self.state, "connected": bool(self.state)}

    def recent(self, after: int = 0) -> list[dict[str, Any]]:
        with self._lock:
            return [e for e in self.events if e["seq"] > after]

    def listeners(self, topic: str) -> int:
        """How many subscribers ``<namespace>/<topic>`` has (0 before the node is up)."""
        if not self.up or not hasattr(self, "_pubs"):
            return 0
        return self._pubs[topic].get_num_connections()

    def send(self, topic: str, value: Any) -> None:
        """Publish ``value`` on ``<namespace>/<topic>`` (InputError when the node is not up yet)."""
        if not self.up or not hasattr(self, "_pubs"):
            raise InputError("the console's ROS node is not connected to a master yet", place=topic)
        self._pubs[topic].publish(self._types[topic](value))


PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8"><title>vaplan: ROS executive</title>
<style>body{font:14px system-ui;margin:1.5em;max-width:52em}pre{background:#f4f4f4;padding:.6em}
button{margin:.2em}#prompt{font-weight:bold}</style></head><body>
<h1>ROS executive</h1><div id="st">connecting...</div><div id="prompt"></div>
<div><button data-c="hold">hold</button><button data-c="resume">resume</button><button data-c="stop">stop</button>
A_L <input id="lv" type="number" min="0" style="width:4em"><button id="setlv">set</button></div>
<div>answer <input id="ans" placeholder="ok | retry | fault REASON"><button id="send">send</button>
<button id="yes">approve proposal</button><button id="no">decline</button></div><pre id="ev"></pre>
<script>
const tok=sessionStorage.getItem("vaplan-token");const H={"Content-Type":"application/json"};
if(tok)H["Authorization"]="Bearer "+tok;
const post=(p,b)=>fetch(p,{method:"POST",headers:H,body:JSON.stringify(b)});
document.querySelectorAll("[data-c]").forEach(b=>b.onclick=()=>post("command",{command:b.dataset.c}));
document.getElementById("setlv").onclick=()=>post("level",{level:+document.getElementById("lv").value});
document.getElementById("send").onclick=()=>post("answer",{answer:document.getElementById("ans").value});
document.getElementById("yes").onclick=()=>post("proposal",{approve:true});
document.getElementById("no").onclick=()=>post("proposal",{approve:false});
let after=0;const lines=[];
async function tick(){try{const s=await (await fetch("state",{headers:H})).json();
document.getElementById("st").textContent=s.connected?`${s.task}: ${s.status}, node ${s.node||"-"} `+
`(${s.subtask||"-"}, ${s.mode||"-"}), level ${s.level}, autonomous {${s.plan.join(", ")}}`:"waiting for /vaplan/state";
document.getElementById("prompt").textContent=s.prompt?(s.prompt+" ("+s.successors.join(", ")+")"):"";
const ev=await (await fetch("events?after="+after,{headers:H})).json();
for(const e of ev){after=e.seq;lines.push(e.kind+" "+JSON.stringify(e.row));}
document.getElementById("ev").textContent=lines.slice(-30).join("\\n");}catch(e){}
setTimeout(tick,500);}tick();
</script></body></html>"""


def router(link: RosLink | None = None, **options: Any):
    """A FastAPI ``APIRouter`` serving :class:`RosLink` (mount it at :data:`ROS_PREFIX`)."""
    require("fastapi", "web")
    from fastapi import APIRouter, Request
    from fastapi.responses import HTMLResponse

    ln = link if link is not None else RosLink(**options)
    r = APIRouter()

    async def body(request: Request, key: str) -> Any:
        raw = await request.body()
        if len(raw) > 4096:
            raise InputError("request body too large", place=key)
        try:
            doc = json.loads(raw)
        except ValueError:
            raise InputError("expected a JSON object", place=key) from None
        if not isinstance(doc, dict) or key not in doc:
            raise InputError(f"expected a JSON object with {key!r}", place=key)
        return doc[key]

    @r.get("/", response_class=HTMLResponse)
    async def page():
        return PAGE

    @r.get("/state")
    async def state():
        return ln.snapshot()

    @r.get("/events")
    async def events(after: int = 0):
        return ln.recent(after)

    @r.post("/command")
    async def command(request: Request):
        word = await body(request, "command")
        check_choice(word, "command", COMMANDS, place="command")
        ln.send("command", word)
        return {"sent": word}

    @r.post("/level")
    async def level(request: Request):
        v = check_int(await body(request, "level"), "level", low=0, place="level")
        ln.send("autonomy_level", v)
        return {"sent": v}

    @r.post("/answer")
    async def answer(request: Request):
        v = await body(request, "answer")
        if not isinstance(v, str) or len(v) > 200:
            reject(v, "answer", "a string of at most 200 characters", place="answer")
        ln.send("answer", v)
        return {"sent": v}

    @r.post("/proposal")
    async def proposal(request: Request):
        v = await body(request, "approve")
        if not isinstance(v, bool):
            reject(v, "approve", "true or false", shown=repr(v), place="approve")
        ln.send("proposal_answer", v)
        return {"sent": v}

    r.link = ln  # type: ignore[attr-defined]
    return r
