# Severity levels (rcutils' and Python logging's values).
byte DEBUG=10
byte INFO=20
byte WARN=30
byte ERROR=40
byte FATAL=50

# When the line was logged.
builtin_interfaces/Time stamp
# One of the levels above.
uint8 level
# The logger's name (a node's: its namespace and name joined by dots).
string name
# The line itself.
string msg
# Where in the source it was logged.
string file
string function
uint32 line
