# One vaplan runtime event (on /vaplan/events).
# kind "execution": a module execution, json = the journal row (trial-store columns and more);
# any other kind (trial-begin, trial-end, level, proposal, hold, resume, stop, ...): json = its payload.
Header header
string kind
string trial_id
string node
string subtask
string mode
string result
string next_node
string json
