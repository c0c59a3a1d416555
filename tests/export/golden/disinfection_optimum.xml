<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="ARNA_disinfection__average_operator_">
  <BehaviorTree ID="ARNA_disinfection__average_operator_">
    <Sequence name="ARNA disinfection (average operator) (autonomous: P1, P2)">
      <Script name="plan" code="P1_mode:='autonomous'; P2_mode:='autonomous'; P3_mode:='manual'; P4_mode:='manual'; P5_mode:='manual'; P6_mode:='manual'; P7_mode:='manual'; vaplan_abort:=false" />
      <RetryUntilSuccessful num_attempts="100" name="restart from S on a failure that restarts">
        <Sequence name="attempt" _successIf="vaplan_abort">
          <SubTree ID="node_S" _autoremap="true" />
        </Sequence>
      </RetryUntilSuccessful>
      <ScriptCondition name="not aborted" code="vaplan_abort == false" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_S">
    <Sequence name="S">
      <Fixed_S name="fixed step S" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_align" _autoremap="true" name="align (p=1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_align">
    <Sequence name="align">
      <SubTree ID="P2" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_target_id" _autoremap="true" name="target_id (p=1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_target_id">
    <Sequence name="target_id">
      <!-- vaplan: target_id: the failure transition to track (failure_to) has no decorator form here (only retries of the node itself and restarts from S do); this tree treats that failure as terminal -->
      <SubTree ID="P1" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_align_auto" _autoremap="true" name="align_auto (p=0.1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_align_auto">
    <Sequence name="align_auto">
      <!-- vaplan: align_auto: the failure transition to track (failure_to) has no decorator form here (only retries of the node itself and restarts from S do); this tree treats that failure as terminal -->
      <SubTree ID="P2" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_track" _autoremap="true" name="track (p=0.5)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_track">
    <Sequence name="track">
      <SubTree ID="P3" _autoremap="true" />
      <SubTree ID="node_kinematics" _autoremap="true" name="kinematics (p=0.84)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_kinematics">
    <Sequence name="kinematics">
      <!-- vaplan: kinematics: the failure transition to align (failure_to) has no decorator form here (only retries of the node itself and restarts from S do); this tree treats that failure as terminal -->
      <SubTree ID="P4" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_placement" _autoremap="true" name="placement (p=0.77)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_placement">
    <Sequence name="placement">
      <!-- vaplan: placement: the failure transition to kinematics (failure_to) has no decorator form here (only retries of the node itself and restarts from S do); this tree treats that failure as terminal -->
      <SubTree ID="P6" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_coverage" _autoremap="true" name="coverage (p=0.73)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_coverage">
    <Sequence name="coverage">
      <!-- vaplan: coverage: the failure transition to placement (failure_to) has no decorator form here (only retries of the node itself and restarts from S do); this tree treats that failure as terminal -->
      <SubTree ID="P7" _autoremap="true" _onFailure="vaplan_abort:=true" />
      <AlwaysSuccess name="goal G (p=0.85)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="P2">
    <Switch2 name="P2: Alignment of robot to target" variable="{P2_mode}" case_1="autonomous" case_2="manual">
      <P2Autonomous name="P2Autonomous (p=0.75)" />
      <P2Manual name="P2Manual (p=0.68)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P1">
    <Switch2 name="P1: Target identification" variable="{P1_mode}" case_1="autonomous" case_2="manual">
      <P1Autonomous name="P1Autonomous (p=0.1)" />
      <P1Manual name="P1Manual (p=0.63)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P3">
    <Switch2 name="P3: Corrections to object tracking" variable="{P3_mode}" case_1="autonomous" case_2="manual">
      <P3Autonomous name="P3Autonomous (p=0.59)" />
      <P3Manual name="P3Manual (p=0.84)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P4">
    <Switch2 name="P4: Assignment of kinematic bounds" variable="{P4_mode}" case_1="autonomous" case_2="manual">
      <P4Autonomous name="P4Autonomous (p=0.33)" />
      <P4Manual name="P4Manual (p=0.77)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P6">
    <Switch2 name="P6: Placement of end-effector" variable="{P6_mode}" case_1="autonomous" case_2="manual">
      <P6Autonomous name="P6Autonomous (p=0.84)" />
      <P6Manual name="P6Manual (p=0.73)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P7">
    <Switch2 name="P7: Tracking of coverage trajectory" variable="{P7_mode}" case_1="autonomous" case_2="manual">
      <P7Autonomous name="P7Autonomous (p=0.87)" />
      <P7Manual name="P7Manual (p=0.85)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="Fixed_S" />
    <Action ID="P2Autonomous" />
    <Action ID="P2Manual" />
    <Action ID="P1Autonomous" />
    <Action ID="P1Manual" />
    <Action ID="P3Autonomous" />
    <Action ID="P3Manual" />
    <Action ID="P4Autonomous" />
    <Action ID="P4Manual" />
    <Action ID="P6Autonomous" />
    <Action ID="P6Manual" />
    <Action ID="P7Autonomous" />
    <Action ID="P7Manual" />
  </TreeNodesModel>
</root>
