# Bin picking with VAP+, thesis Ch. 6, uncluttered workspace (Table 6.2: third trial, after learning).
#
# Sources
#   - Module probabilities and times: Table 6.2, "Uncluttered" columns. "Prob." is read as the
#     probability that the module succeeds; "Time" as its cost mu in seconds.
#   - Structure: section 6.1 (Fig. 6.2 is missing): P3 (object selection/tracking) must precede an
#     autonomous P1 (XY positioning): the `xy` node's autonomous mode is a zero-cost dispatch into
#     `select`, followed by the autonomous XY module at `xy_auto`. P2 (roll) and P4 (height) may come in
#     either order: the fixed step `order` offers both orders as outcome groups, the cheaper one taken
#     (Model II), so P2 and P4 each label two nodes. P5 (grasp and lift) is last.
#   - Failures: every failure is a hard fault ("physical situations in which the entire process must
#     be restarted", section 6.2): the arm goes back to the imaging pose, then the pick starts again
#     (`failure_to: S`).
# Assumptions (not in the thesis)
#   - Going back to the imaging pose costs RESET = 10 s (the failure cost, paid before the restart).
#   - Table 6.2's probabilities count an operator's re-attempt of a subtask (a soft error) as a
#     failure of that module, as section 6.2 says; the table does not separate soft errors from
#     hard faults, so here every failure restarts.
#   - The start state and the order choice are fixed steps of zero cost.
# Two readings (docs/planners.md): `--semantics finish` (the default) gives the expected time to finish a
# pick, restarts included; `--semantics thesis` ends every failure at the 10 s reset (Eq. 3.11-3.15):
# the expected time of one pass, which succeeds with probability 0.32-0.52 (uncluttered) or 0.09-0.40
# (cluttered) depending on the plan. The README, section "Thesis vs vaplan", puts the published
# predicted costs (Tables 6.3, 6.4) beside both.
format: vaplan/1
name: Bin picking (uncluttered)
units: s
start: S
subtasks:
  P1: Positioning of the end-effector in the XY plane
  P2: Rotation of the end-effector about Z (roll alignment)
  P3: Selection and tracking of the target object
  P4: Setting the height of the end-effector
  P5: Grasp and lift
nodes:
  S:
    fixed: {next: [{to: xy, p: 1}]}
  xy:
    subtask: P1
    manual: {cost: 2.4, next: [{to: order, p: 0.8}], failure_cost: 10, failure_to: S}
    autonomous: {next: [{to: select, p: 1}]}
  select:
    subtask: P3
    autonomous: {cost: 5.4, next: [{to: xy_auto, p: 0.7}], failure_cost: 10, failure_to: S}
    manual: {cost: 1.9, next: [{to: xy_auto, p: 0.7}], failure_cost: 10, failure_to: S}
  xy_auto:
    subtask: P1
    autonomous: {cost: 2.8, next: [{to: order, p: 0.7}], failure_cost: 10, failure_to: S}
  order:
    fixed:
      groups:
        - next: [{to: roll_first, p: 1}]
        - next: [{to: height_first, p: 1}]
  roll_first:
    subtask: P2
    autonomous: {cost: 4.9, next: [{to: height_second, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 3.0, next: [{to: height_second, p: 0.9}], failure_cost: 10, failure_to: S}
  height_second:
    subtask: P4
    autonomous: {cost: 4.1, next: [{to: grasp, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 6.3, next: [{to: grasp, p: 0.9}], failure_cost: 10, failure_to: S}
  height_first:
    subtask: P4
    autonomous: {cost: 4.1, next: [{to: roll_second, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 6.3, next: [{to: roll_second, p: 0.9}], failure_cost: 10, failure_to: S}
  roll_second:
    subtask: P2
    autonomous: {cost: 4.9, next: [{to: grasp, p: 0.9}], failure_cost: 10, failure_to: S}
    manual: {cost: 3.0, next: [{to: grasp, p: 0.9}], failure_cost: 10, failure_to: S}
  grasp:
    subtask: P5
    autonomous: {cost: 1.9, next: [{to: G, p: 0.8}], failure_cost: 10, failure_to: S}
    manual: {cost: 4.2, next: [{to: G, p: 0.8}], failure_cost: 10, failure_to: S}
  G: {goal: true}
