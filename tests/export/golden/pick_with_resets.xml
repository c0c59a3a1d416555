<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="Pick_with_resets">
  <BehaviorTree ID="Pick_with_resets">
    <Sequence name="Pick with resets (autonomous: none)">
      <Script name="plan" code="locate_mode:='manual'; grasp_mode:='manual'; vaplan_abort:=false" />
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
      <SubTree ID="node_find" _autoremap="true" name="find (p=1)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_find">
    <Sequence name="find">
      <SubTree ID="locate" _autoremap="true" />
      <SubTree ID="node_take" _autoremap="true" name="take (p=0.99)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="node_take">
    <Sequence name="take">
      <SubTree ID="grasp" _autoremap="true" />
      <AlwaysSuccess name="goal G (p=0.97)" />
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="locate">
    <Switch2 name="locate: Find the object" variable="{locate_mode}" case_1="autonomous" case_2="manual">
      <locateAutonomous name="locateAutonomous (p=0.9)" />
      <locateManual name="locateManual (p=0.99)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <BehaviorTree ID="grasp">
    <Switch2 name="grasp: Grasp and lift" variable="{grasp_mode}" case_1="autonomous" case_2="manual">
      <graspAutonomous name="graspAutonomous (p=0.6)" />
      <graspManual name="graspManual (p=0.97)" />
      <AlwaysFailure name="unknown mode" />
    </Switch2>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="Fixed_S" />
    <Action ID="locateAutonomous" />
    <Action ID="locateManual" />
    <Action ID="graspAutonomous" />
    <Action ID="graspManual" />
  </TreeNodesModel>
</root>
