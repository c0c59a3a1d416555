# The Ch. 2 (VAP, Alg. 2.1) form of the cell's task: a strict chain, every subtask switchable.
# P3 (selection) comes first, so an autonomous P1 always has a target (Ch. 2's decomposition
# "Object Identification, Position, Orientation, Placement, Collection"). Placeholder numbers
# (Table 6.2, uncluttered) are replaced by the experiment's fitted per-subtask values.
# Failures stay terminal here (a flat failure cost, no `failure_to`): the Ch. 2 experiment counts
# the trials that end in a fault per A_L (Tables 2.1-2.3), it does not run them to the finish.
format: vaplan/1
name: Bin picking chain (simulated cell, VAP)
units: s
start: select
subtasks:
  P3: Selection and tracking of the target object
  P1: Positioning of the end-effector in the XY plane
  P2: Rotation of the end-effector about Z (roll alignment)
  P4: Setting the height of the end-effector
  P5: Grasp and lift
nodes:
  select:
    subtask: P3
    autonomous: {cost: 5.4, next: [{to: xy, p: 0.7}], failure_cost: 10}
    manual: {cost: 3.2, next: [{to: xy, p: 0.7}], failure_cost: 10}
  xy:
    subtask: P1
    autonomous: {cost: 2.8, next: [{to: roll, p: 0.7}], failure_cost: 10}
    manual: {cost: 3.2, next: [{to: roll, p: 0.5}], failure_cost: 10}
  roll:
    subtask: P2
    autonomous: {cost: 4.9, next: [{to: height, p: 0.9}], failure_cost: 10}
    manual: {cost: 4.3, next: [{to: height, p: 0.8}], failure_cost: 10}
  height:
    subtask: P4
    autonomous: {cost: 4.1, next: [{to: grasp, p: 0.9}], failure_cost: 10}
    manual: {cost: 5.6, next: [{to: grasp, p: 0.8}], failure_cost: 10}
  grasp:
    subtask: P5
    autonomous: {cost: 1.9, next: [{to: G, p: 0.8}], failure_cost: 10}
    manual: {cost: 5.2, next: [{to: G, p: 0.8}], failure_cost: 10}
  G: {goal: true}
