# The planner's next camera pose and why it was chosen (FF3D Algorithm 1).
std_msgs/Header header              # frame: base_link
geometry_msgs/Pose camera_pose      # target pose of the camera optical frame in base_link
float64 information_gain_before     # IG at the current camera pose
float64 information_gain_after      # IG at the target pose
uint32[] fruit_ids                  # the fruits the view was planned for (map ids, unconfirmed candidates too): the under-observed ones, or all when none is; same order as the occlusion arrays
float64[] occlusion_before          # occlusion level I(v) of each at the current pose
float64[] occlusion_after           # occlusion level I(v) of each at the target pose
bool reachable                      # the UR5 analytic IK found a solution within joint limits
float64[6] joint_positions          # UR5 joints, rad: shoulder_pan, shoulder_lift, elbow, wrist_1, wrist_2, wrist_3
uint32 iterations                   # optimiser iterations used
