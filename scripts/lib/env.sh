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
# numba's on-disk cache keys a compiled function on the file that defines it only: an edit to a module
# it calls (emt/_sources.py for the kernel) would leave a stale compiled version in use. One cache
# directory per version of the compiled packages' sources; older ones are removed.
_iq_numba="$(LC_ALL=C; cat "$root"/ros_ws/src/grid_sim/grid_sim/emt/*.py "$root"/ros_ws/src/iq_relay/iq_relay/core/*.py \
  | sha1sum | cut -c1-16)"  # C collation: the files in byte order, as the test sorts them
if [ -z "${NUMBA_CACHE_DIR:-}" ]; then
  export NUMBA_CACHE_DIR="$root/.cache/numba/$_iq_numba"
  if [ ! -d "$NUMBA_CACHE_DIR" ]; then
    mkdir -p "$NUMBA_CACHE_DIR"
    find "$root/.cache/numba" -mindepth 1 -maxdepth 1 -type d ! -name "$_iq_numba" -exec rm -rf {} + 2>/dev/null || true
  fi
fi
unset _iq_numba
