# The two readings of a task file side by side (docs/planners.md, "Two readings"): the README's pick,
# where a failure returns the arm to its start pose (10 s, measured) and the pick starts again.
#
# Sources
#   - The README tutorial's pick (`vaplan.testing.toy_task("pick")`): module times and success
#     probabilities are illustrative, robot quick but fallible, operator slow but sure.
# Assumptions
#   - Every failure costs RESET = 10 s (the failure cost: driving back to the start pose) and then
#     restarts the pick (`failure_to: S`).
#   - The finish reading (`--semantics finish`, the default) pays the 10 s and starts again: E is the
#     expected time to a picked object, restarts included. The thesis reading (`--semantics thesis`,
#     Eq. 3.11-3.15 as printed) ends the task at the failure and charges the 10 s only: E is the
#     expected time of one attempt, which fails 46 % of the time at full autonomy.
#   - The plans differ: finish runs `locate` autonomously (E = 8.9 s); thesis runs both subtasks
#     autonomously (E = 7.5 s, P(goal) = 0.54), since under it a failure costs only the reset.
#     Leave `failure_cost` out and the thesis reading derives the restart's cost to go, E(S), as
#     its failure cost: the two readings then agree.
format: vaplan/1
name: Pick with resets
units: s
start: S
subtasks:
  locate: Find the object
  grasp: Grasp and lift
nodes:
  S: {fixed: {next: [{to: find, p: 1}]}}
  find:
    subtask: locate
    autonomous: {cost: 2, next: [{to: take, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 6, next: [{to: take, p: 0.99}], failure_cost: 10, failure_to: S}
  take:
    subtask: grasp
    autonomous: {cost: 1, next: [{to: G, p: 0.6}], failure_cost: 10, failure_to: S}
    manual: {cost: 5, next: [{to: G, p: 0.97}], failure_cost: 10, failure_to: S}
  G: {goal: true}
