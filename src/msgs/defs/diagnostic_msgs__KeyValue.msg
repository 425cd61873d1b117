# What to label this value when viewing.
string key
# A value to track over time.
string value
