# ARNA disinfection with more than two modes and a scene that changes (vaplan's extension of thesis
# Ch. 5; the two-mode numbers are those of disinfection.yaml).
#
# Sources
#   - Every autonomous and manual module: disinfection.yaml (thesis Table 5.1, its reading of "Prob."
#     and its failure models, section 5.2).
#   - The modes beyond two follow the thesis' future work: "multiple degrees of sub executive level of
#     control within the 'manual' modules" (graded autonomy) and "inclusion of multiple machine modules
#     for certain subtasks, integrated ... by automatic scene analysis" (changes in light "almost
#     exclusively" impact object recognition).
# Assumptions (the thesis gives no numbers for these)
#   - P1 has a second robot module, `autonomous_cascade` (a cascade-style detector beside the
#     depth-proud-region one): slower (30 s), p 0.08.
#   - P6 has a graded mode, `assisted` (degree 0.5): the person marks the coverage start on the image
#     and the robot servos there: 9 s, p 0.90, its failures falling back to kinematic bounding as the
#     manual mode's do.
#   - Two scenes: `clear` (p 0.8, the file's values) and `glare` (p 0.2): glare hurts the modules that
#     servo on the camera image: autonomous object tracking (P3) p 0.59 -> 0.30, autonomous placement
#     (P6) 0.84 -> 0.40, assisted placement 0.90 -> 0.50; the person's own modules are not changed.
#   - Resets cost 60 s as in disinfection.yaml.
format: vaplan/1
name: ARNA disinfection (average operator), several modes and scenes
units: s
modes: {manual: 0, assisted: 0.5, autonomous: 1, autonomous_cascade: 1}
contexts:
  clear: {p: 0.8}
  glare:
    p: 0.2
    changes:
      nodes.track.autonomous.next[0].p: 0.30
      nodes.placement.autonomous.groups[0].next[0].p: 0.40
      nodes.placement.assisted.groups[0].next[0].p: 0.50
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
    autonomous_cascade: {cost: 30, next: [{to: align_auto, p: 0.08}], failure_to: track}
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
    assisted:
      cost: 9
      groups:
        - {next: [{to: coverage, p: 0.90}], failure_to: kinematics}
  coverage:
    subtask: P7
    autonomous: {cost: 21, next: [{to: G, p: 0.87}], failure_to: placement}
    manual: {cost: 13, next: [{to: G, p: 0.85}], failure_to: placement}
  G: {goal: true}
