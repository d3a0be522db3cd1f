"""Active standstill tests: on a detection, and where the machine permits it, the axis is
held and a 1-3 s test chosen by the detection's signature decides which fault it is
(docs/fdi.md, "Active standstill tests")."""
