<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="Bin_picking__cluttered_">
  <BehaviorTree ID="Bin_picking__cluttered_">
    <Sequence name="Bin picking (cluttered) (autonomous: none)">
      <Script name="plan" code="P1_mode:='manual'; P2_mode:='manual'; P3_mode:='manual'; P4_mode:='manual'; P5_mode:='manual'; vaplan_abort:=false" />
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
      <SubTree ID="node_xy" _autoremap="true" name="xy (p=1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_xy">
    <Sequence name="xy">
      <SubTree ID="P1" _autoremap="true" />
      <SubTree ID="node_order" _autoremap="true" name="order (p=0.8)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_order">
    <Sequence name="order">
      <Fixed_order name="fixed step order" _onFailure="vaplan_abort:=true" />
      <SubTree ID="node_roll_first" _autoremap="true" name="roll_first (p=1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_roll_first">
    <Sequence name="roll_first">
      <SubTree ID="P2" _autoremap="true" />
      <SubTree ID="node_height_second" _autoremap="true" name="height_second (p=0.8)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_height_second">
    <Sequence name="height_second">
      <SubTree ID="P4" _autoremap="true" />
      <SubTree ID="node_grasp" _autoremap="true" name="grasp (p=0.9)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_grasp">
    <Sequence name="grasp">
      <SubTree ID="P5" _autoremap="true" />
      <AlwaysSuccess name="goal G (p=0.7)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="P1">
    <Switch2 name="P1: Positioning of the end-effector in the XY plane" variable="{P1_mode}" case_1="autonomous" case_2="manual">
      <P1Autonomous name="P1Autonomous (p=0.85)" />
      <P1Manual name="P1Manual (p=0.8)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P2">
    <Switch2 name="P2: Rotation of the end-effector about Z (roll alignment)" variable="{P2_mode}" case_1="autonomous" case_2="manual">
      <P2Autonomous name="P2Autonomous (p=0.6)" />
      <P2Manual name="P2Manual (p=0.8)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P4">
    <Switch2 name="P4: Setting the height of the end-effector" variable="{P4_mode}" case_1="autonomous" case_2="manual">
      <P4Autonomous name="P4Autonomous (p=0.6)" />
      <P4Manual name="P4Manual (p=0.9)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="P5">
    <Switch2 name="P5: Grasp and lift" variable="{P5_mode}" case_1="autonomous" case_2="manual">
      <P5Autonomous name="P5Autonomous (p=0.7)" />
      <P5Manual name="P5Manual (p=0.7)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="Fixed_S" />
    <Action ID="Fixed_order" />
    <Action ID="P1Autonomous" />
    <Action ID="P1Manual" />
    <Action ID="P2Autonomous" />
    <Action ID="P2Manual" />
    <Action ID="P4Autonomous" />
    <Action ID="P4Manual" />
    <Action ID="P5Autonomous" />
    <Action ID="P5Manual" />
  </TreeNodesModel>
</root>
