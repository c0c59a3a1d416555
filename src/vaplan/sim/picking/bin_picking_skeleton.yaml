# The simulated picking cell's skeleton (thesis Ch. 6, section 6.1), vaplan/1.
#
# Structure as examples/bin_picking_uncluttered.yaml: P3 (object selection/tracking) must precede an
# autonomous P1 (XY positioning) -- the `xy` node's autonomous mode is a zero-cost dispatch into
# `select`, then the autonomous XY module at `xy_auto`; P2 (roll) and P4 (height) in either order via
# the fixed step `order` (two outcome groups, the cheaper taken, Model II); P5 (grasp and lift) last.
# Numbers are placeholders (Table 6.2, uncluttered) until `vaplan experiment bin-picking` fits them
# from the cell's trials. Every failure is a hard fault (section 6.2: "the entire process must be
# restarted"): it goes to `home`, the arm's return to the imaging pose (a fixed step whose cost is
# its measured time, fitted like any module), and the pick starts again at S. The failure itself
# costs nothing (no assumed restart cost): the time to finish is what the trials measure.
format: vaplan/1
name: Bin picking (simulated cell)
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
  home:
    fixed: {cost: 3.0, next: [{to: S, p: 1}]}
  xy:
    subtask: P1
    manual: {cost: 3.2, next: [{to: order, p: 0.5}], failure_to: home}
    autonomous: {next: [{to: select, p: 1}]}
  select:
    subtask: P3
    autonomous: {cost: 5.4, next: [{to: xy_auto, p: 0.7}], failure_to: home}
    manual: {cost: 3.2, next: [{to: xy_auto, p: 0.7}], failure_to: home}
  xy_auto:
    subtask: P1
    autonomous: {cost: 2.8, next: [{to: order, p: 0.7}], failure_to: home}
  order:
    fixed:
      groups:
        - next: [{to: roll_first, p: 1}]
        - next: [{to: height_first, p: 1}]
  roll_first:
    subtask: P2
    autonomous: {cost: 4.9, next: [{to: height_second, p: 0.9}], failure_to: home}
    manual: {cost: 4.3, next: [{to: height_second, p: 0.8}], failure_to: home}
  height_second:
    subtask: P4
    autonomous: {cost: 4.1, next: [{to: grasp, p: 0.9}], failure_to: home}
    manual: {cost: 5.6, next: [{to: grasp, p: 0.8}], failure_to: home}
  height_first:
    subtask: P4
    autonomous: {cost: 4.1, next: [{to: roll_second, p: 0.9}], failure_to: home}
    manual: {cost: 5.6, next: [{to: roll_second, p: 0.8}], failure_to: home}
  roll_second:
    subtask: P2
    autonomous: {cost: 4.9, next: [{to: grasp, p: 0.9}], failure_to: home}
    manual: {cost: 4.3, next: [{to: grasp, p: 0.8}], failure_to: home}
  grasp:
    subtask: P5
    autonomous: {cost: 1.9, next: [{to: G, p: 0.8}], failure_to: home}
    manual: {cost: 5.2, next: [{to: G, p: 0.8}], failure_to: home}
  G: {goal: true}
