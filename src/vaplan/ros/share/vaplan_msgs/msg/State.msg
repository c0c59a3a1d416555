# The vaplan executive's state (latched on /vaplan/state).
Header header
string task
string status         # idle | running | holding | finished | stopped
string trial_id
string node           # current node ("" between trials)
string subtask
string mode           # autonomous | manual | fixed
int32 level           # VAP+ level or A_L; -1: none
int32 max_level       # highest level the operator may set; -1: none
string policy
string[] plan         # the autonomous subtasks
string[] proposals    # pending planner proposals, each a JSON object
string prompt         # what a manual module asks the operator ("" when nothing is asked)
string[] successors   # the answers the prompt accepts
float32 progress      # feedback of the running module, 0 .. 1
