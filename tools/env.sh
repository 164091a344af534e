# Source this file (bash) to use the built workspace: venv, ROS 2 wheels, lc_predictor.
# shellcheck shell=bash
_lc_root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
export VIRTUAL_ENV=$_lc_root/.venv
export PATH=$VIRTUAL_ENV/bin:$PATH
export AMENT_PREFIX_PATH=$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}
export CMAKE_PREFIX_PATH=$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
# colcon's setup scripts read unset variables: relax nounset (set -u) while sourcing them.
case $- in *u*) _lc_nounset=1; set +u ;; *) _lc_nounset= ;; esac
# shellcheck disable=SC1091
source "$_lc_root/install/setup.bash"
[ -n "$_lc_nounset" ] && set -u
unset _lc_nounset
# the package's executables (what `ros2 run lc_predictor <name>` starts on a ROS system)
export PATH=$_lc_root/install/lc_predictor/lib/lc_predictor:$PATH
# Fast DDS discovery profile of the package: a restarted node is discovered at once
export FASTRTPS_DEFAULT_PROFILES_FILE=${FASTRTPS_DEFAULT_PROFILES_FILE:-$_lc_root/config/fastdds_discovery.xml}
unset _lc_root
