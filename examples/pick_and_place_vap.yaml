# A sequential pick-and-place task for VAP (thesis Ch. 2, Eq. 2.3-2.7, Alg. 2.1).
#
# Sources
#   - Subtasks: the Baxter pick-and-place decomposition of section 2.4 (object identification,
#     XY positioning, yaw alignment, then a fixed grasp step), in the order the state machine runs them.
#   - Numbers: illustrative (Tables 2.1-2.3 report whole-task times and failure rates per A_L, not
#     per-module ones): autonomous modules fast but fallible, manual ones slow but sure.
# Assumptions
#   - A failure restarts the pick (`failure_to: S`) after returning the arm to its start pose, which
#     costs 5 s (the failure cost); E(start) is the expected time to finish, restarts included
#     (`--semantics thesis` ends the task at the failure instead: one pass, Eq. 3.11-3.15).
#   - The grasp is a fixed autonomous step (cost 3 s, success 0.95); Eq. 2.6's one-pass product
#     (`vaplan vap`, "P(goal) (2.6)") is over the three subtasks and leaves it out.
format: vaplan/1
name: Pick and place (VAP chain)
units: s
start: S
subtasks:
  ID: Object identification
  XY: XY positioning over the object
  YAW: Yaw alignment of the gripper
nodes:
  S:
    fixed: {next: [{to: identify, p: 1}]}
  identify:
    subtask: ID
    autonomous: {cost: 1.5, next: [{to: position, p: 0.80}], failure_cost: 5, failure_to: S}
    manual: {cost: 6.0, next: [{to: position, p: 0.98}], failure_cost: 5, failure_to: S}
  position:
    subtask: XY
    autonomous: {cost: 2.0, next: [{to: align, p: 0.92}], failure_cost: 5, failure_to: S}
    manual: {cost: 7.5, next: [{to: align, p: 0.97}], failure_cost: 5, failure_to: S}
  align:
    subtask: YAW
    autonomous: {cost: 1.0, next: [{to: grasp, p: 0.70}], failure_cost: 5, failure_to: S}
    manual: {cost: 4.0, next: [{to: grasp, p: 0.99}], failure_cost: 5, failure_to: S}
  grasp:
    fixed: {cost: 3.0, next: [{to: G, p: 0.95}], failure_cost: 5, failure_to: S}
  G: {goal: true}
