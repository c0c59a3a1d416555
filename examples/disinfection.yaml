# ARNA disinfection task, thesis Ch. 5, the average operator over 15 users.
#
# Sources
#   - Module probabilities and times: Table 5.1 (autonomous and manual, averaged over all samples).
#   - "Prob.": section 5.1 calls the data "the probabilities of successful completion of each
#     subtask". This file departs from that and reads "Prob." as the probability that the module
#     FAILS (each `p` below is 1 - Prob.): under the finish reading, success rates (modules that
#     succeed 13-90 % of the time, failures restarting) make the average operator's expected time to
#     finish over 7 hours. Under the thesis reading success rates come near Table 5.2 (README,
#     "Thesis vs vaplan"). Which module looks more reliable turns on this choice (Coverage's
#     autonomous module, 0.13, fails less often than the manual one, 0.15, as a failure rate, and
#     succeeds less often as a success rate), and so does the comparison with Table 5.3's user, of
#     whom the text says only that the "manual performance had a total cost of 120.1, fully 40%
#     greater than the average user". "Time" is the module's cost mu in seconds.
#   - Structure: the prose of section 5.2 and Fig. 5.1 (the figure itself is missing):
#       * target identification (P1) is needed only before autonomous alignment (P2): the `align`
#         node's autonomous mode is a zero-cost dispatch into `target_id`, followed by the autonomous
#         alignment module at `align_auto` (so P2 labels two nodes, as Fig. 6.2 allows);
#       * manual kinematic bounds (P4) may skip tracking-mode selection (P5) and go straight to
#         placement (P6); after autonomous P4, P5 is required.
#   - Failure models, section 5.2's list, as transitions (`failure_to`):
#       * Model III forward (P1: "a failure can be rectified at a later point ... allowing for a
#         transition to the object tracking state"; P2: "as with identification, rectifiable",
#         "the feedforward cost"): a failed P1 or P2 continues at object tracking (P3, `track`) with
#         no failure cost of its own (the correction is P3's measured time);
#       * Model III back (P7: "all failures must transition to earlier states"): a failed coverage
#         goes back to placement (P6), on which it is contingent;
#       * Model I (P3, P5: "failure results in a process reset"): back to the start S;
#       * Model II (P4: "the autonomous process failure requires a reset, but a manual failure need
#         only fail back to target alignment"): autonomous back to S, manual back to `align`;
#       * Model II (P6: "a mixed class problem"; the thesis names no destination): an autonomous
#         failure resets (back to S); a manual failure falls back to kinematic bounding (P4,
#         `kinematics`). Our choice: placement starts the coverage plan from the bounds P4 computes,
#         so a misplaced end-effector is re-bounded rather than re-aligned; the simulated cell
#         (sim/disinfection) makes the same choice.
# Assumptions (the thesis gives no numbers for these)
#   - A reset costs RESET = 60 s (bringing the robot back to the start pose), the failure cost paid
#     before the process starts again; any other failure costs nothing itself: the modules it goes
#     to run again and their times are charged again.
#   - The start state S is a fixed step of zero cost.
# Two readings (docs/planners.md): `--semantics finish` (the default) gives the expected time to finish,
# restarts included; `--semantics thesis` ends every failure at a constant (Eq. 3.11-3.15): the 60 s of
# a reset, E(destination) of the finish reading for the others. The README, section "Thesis vs vaplan", puts the published
# level costs (Table 5.2) beside both.
format: vaplan/1
name: ARNA disinfection (average operator)
units: s
start: S
subtasks:
  P1: Target identification
  P2: Alignment of robot to target
  P3: Corrections to object tracking
  P4: Assignment of kinematic bounds
  P5: Measurement and tracking mode selection
  P6: Placement of end-effector
  P7: Tracking of coverage trajectory
nodes:
  S:
    fixed: {cost: 0, next: [{to: align, p: 1}]}
  align:
    subtask: P2
    manual: {cost: 35, next: [{to: track, p: 0.68}], failure_to: track}
    autonomous: {cost: 0, next: [{to: target_id, p: 1}]}
  target_id:
    subtask: P1
    autonomous: {cost: 24, next: [{to: align_auto, p: 0.10}], failure_to: track}
    manual: {cost: 36, next: [{to: align_auto, p: 0.63}], failure_to: track}
  align_auto:
    subtask: P2
    autonomous: {cost: 17, next: [{to: track, p: 0.50}], failure_to: track}
  track:
    subtask: P3
    autonomous: {cost: 13, next: [{to: kinematics, p: 0.59}], failure_cost: 60, failure_to: S}
    manual: {cost: 49, next: [{to: kinematics, p: 0.84}], failure_cost: 60, failure_to: S}
  kinematics:
    subtask: P4
    autonomous:
      cost: 15
      groups:
        - {next: [{to: tracking_mode, p: 0.33}], failure_cost: 60, failure_to: S}
    manual:
      cost: 47
      groups:
        - {next: [{to: placement, p: 0.77}], failure_to: align}
        - {next: [{to: tracking_mode, p: 0.77}], failure_to: align}
  tracking_mode:
    subtask: P5
    autonomous: {cost: 24, next: [{to: placement, p: 0.64}], failure_cost: 60, failure_to: S}
    manual: {cost: 13, next: [{to: placement, p: 0.85}], failure_cost: 60, failure_to: S}
  placement:
    subtask: P6
    autonomous:
      cost: 11
      groups:
        - {next: [{to: coverage, p: 0.84}], failure_cost: 60, failure_to: S}
    manual:
      cost: 15
      groups:
        - {next: [{to: coverage, p: 0.73}], failure_to: kinematics}
  coverage:
    subtask: P7
    autonomous: {cost: 21, next: [{to: G, p: 0.87}], failure_to: placement}
    manual: {cost: 13, next: [{to: G, p: 0.85}], failure_to: placement}
  G: {goal: true}
