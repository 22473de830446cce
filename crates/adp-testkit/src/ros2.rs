//! ROS 2 message definitions as ROS 2's MCAP writers store them (the `ros2msg` schema
//! text: the type's own fields, then each dependency after a `====` line and a
//! `MSG: pkg/Type` header, comments included).

const SEP: &str =
    "================================================================================";

/// `std_msgs/msg/MultiArrayLayout` and `MultiArrayDimension`, as dependencies.
fn multiarray_deps() -> String {
    format!(
        "{SEP}
MSG: std_msgs/MultiArrayLayout
# This was originally provided as an example message.
# It is deprecated as of Foxy
# It is recommended to create your own semantically meaningful message.
# However if you would like to continue using this please use the equivalent in example_msgs.

# The multiarray declares a generic multi-dimensional array of a
# particular data type.  Dimensions are ordered from outer most
# to inner most.
#
# Accessors should ALWAYS be written in terms of dimension stride
# and specified outer-most dimension first.
#
# multiarray(i,j,k) = data[data_offset + dim_stride[1]*i + dim_stride[2]*j + k]
#
# A standard, 3-channel 640x480 image with interleaved color channels
# would be specified as:
#
# dim[0].label  = \"height\"
# dim[0].size   = 480
# dim[0].stride = 3*640*480 = 921600  (note dim[0] stride is just size of image)
# dim[1].label  = \"width\"
# dim[1].size   = 640
# dim[1].stride = 3*640 = 1920
# dim[2].label  = \"channel\"
# dim[2].size   = 3
# dim[2].stride = 3
#
# The stride of a dimension is the number of elements needed to skip over
# to get to the next element in that dimension.

MultiArrayDimension[] dim # Array describing the dimensions
uint32 data_offset        # padding elements at front of data

{SEP}
MSG: std_msgs/MultiArrayDimension
# This was originally provided as an example message.
# It is deprecated as of Foxy
# It is recommended to create your own semantically meaningful message.
# However if you would like to continue using this please use the equivalent in example_msgs.

string label   # label of given dimension
uint32 size    # size of given dimension (in type units)
uint32 stride  # stride of given dimension
"
    )
}

/// The complete `ros2msg` text of `std_msgs/msg/Float32MultiArray` (or `Float64`).
pub fn multiarray_definition(element: &str) -> String {
    format!(
        "# This was originally provided as an example message.
# It is deprecated as of Foxy
# It is recommended to create your own semantically meaningful message.
# However if you would like to continue using this please use the equivalent in example_msgs.

# Please look at the MultiArrayLayout message definition for
# documentation on all multiarrays.

MultiArrayLayout  layout        # specification of data layout
{element}[]         data          # array of data

{}",
        multiarray_deps()
    )
}

fn pose_deps() -> String {
    format!(
        "{SEP}
MSG: geometry_msgs/Point
# This contains the position of a point in free space
float64 x
float64 y
float64 z

{SEP}
MSG: geometry_msgs/Quaternion
# This represents an orientation in free space in quaternion form.

float64 x 0
float64 y 0
float64 z 0
float64 w 1
"
    )
}

/// The complete `ros2msg` text of `geometry_msgs/msg/Pose`.
pub fn pose_definition() -> String {
    format!(
        "# A representation of pose in free space, composed of position and orientation.

Point position
Quaternion orientation

{}",
        pose_deps()
    )
}

/// The complete `ros2msg` text of `geometry_msgs/msg/PoseStamped`, with `std_msgs/Header`
/// and `builtin_interfaces/Time`.
pub fn pose_stamped_definition() -> String {
    format!(
        "# A Pose with reference coordinate frame and timestamp

std_msgs/Header header
Pose pose

{SEP}
MSG: geometry_msgs/Pose
# A representation of pose in free space, composed of position and orientation.

Point position
Quaternion orientation

{}{SEP}
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.
# This is generally used to communicate timestamped data
# in a particular coordinate frame.

# Two-integer timestamp that is expressed as seconds and nanoseconds.
builtin_interfaces/Time stamp

# Transform frame with which this data is associated.
string frame_id

{SEP}
MSG: builtin_interfaces/Time
# This message communicates ROS Time defined here:
# https://design.ros2.org/articles/clock_and_time.html

# The seconds component, valid over all int32 values.
int32 sec

# The nanoseconds component, valid in the range [0, 1e9).
uint32 nanosec
",
        pose_deps()
    )
}
