# A three-step toy chain shared by the runtime tests.
name: toy chain
start: a
subtasks: {P1: find, P2: grasp, P3: place}
nodes:
  a: {subtask: P1, autonomous: {cost: 2, next: [{to: b, p: 0.9}], failure_cost: 10},
      manual: {cost: 5, next: [{to: b, p: 0.95}], failure_cost: 10}}
  b: {subtask: P2, autonomous: {cost: 3, next: [{to: c, p: 0.8}], failure_cost: 20},
      manual: {cost: 6, next: [{to: c, p: 0.9}], failure_cost: 20}}
  c: {subtask: P3, autonomous: {cost: 1, next: [{to: g, p: 0.95}], failure_cost: 30},
      manual: {cost: 4, next: [{to: g, p: 0.99}], failure_cost: 30}}
  g: {goal: true}
