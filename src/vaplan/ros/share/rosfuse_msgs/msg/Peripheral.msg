# A ROSFuse peripheral (MCU -> host) message (thesis Fig. 4.12).
# The i-th packet member lives at index i of the array its type selects:
# data_types[i] = 0 (float) -> float_members, 1 (string) -> string_members, 2 (int) -> int_members.
Header header
string name
int32 number_members
int32[] data_types
float32[] float_members
string[] string_members
int32[] int_members
