# A ROSFuse peripheral (MCU -> host) message (thesis Fig. 4.12, 4.1.10).
# float_members, string_members and int_members each have number_members elements: member i sits
# at index i of the array data_types[i] selects (0 float -> float_members, 1 string ->
# string_members, 2 int -> int_members) and the other two arrays hold 0 / "" at index i.
# Codes 0 and 2 are Fig. 4.13's; 1 = string is inferred from the arrays' order (float, string, int).
Header header
string name
int32 number_members
int32[] data_types
float32[] float_members
string[] string_members
int32[] int_members
