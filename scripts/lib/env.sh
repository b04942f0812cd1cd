# Sourced: the run-time environment of the lab (ROS 2 from the venv, the built workspace).
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
export AMENT_PREFIX_PATH="$root/.venv"
unset CMAKE_PREFIX_PATH COLCON_PREFIX_PATH
export PATH="$root/.venv/bin:$PATH"
# colcon's setup files read unset variables: source them without nounset.
_iq_nounset=$([[ $- == *u* ]] && echo 1 || true)
set +u
# shellcheck disable=SC1091
source "$root/ros_ws/install/local_setup.bash"
[ -n "$_iq_nounset" ] && set -u
unset _iq_nounset
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Keep discovery on this machine unless the user says otherwise (Kilted ignores ROS_LOCALHOST_ONLY).
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export PYTHONUNBUFFERED=1
