# The global fruit map (or the ground truth of one scan).
std_msgs/Header header
Fruit[] fruits
