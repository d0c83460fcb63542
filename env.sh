# Source this file (`source env.sh`) for a shell with the SQPD cell on the path:
# the .venv (ROS 2 Jazzy wheels, torch, pybullet, ...), the colcon-built ros2_ws and its executables.
# Works from any directory; needs `make setup` to have run once.
_sqpd_root="$(cd "$(dirname "${BASH_SOURCE[0]:-$0}")" && pwd)"
if [ ! -x "$_sqpd_root/.venv/bin/python" ] || [ ! -f "$_sqpd_root/ros2_ws/install/local_setup.sh" ]; then
  echo "env.sh: run 'make setup' in $_sqpd_root first" >&2
  return 1 2>/dev/null || exit 1
fi
export VIRTUAL_ENV="$_sqpd_root/.venv"
export PATH="$VIRTUAL_ENV/bin:$PATH"
export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
export CMAKE_PREFIX_PATH="$VIRTUAL_ENV${CMAKE_PREFIX_PATH:+:$CMAKE_PREFIX_PATH}"
export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
# Fast DDS transports sized for point clouds (the file says why); an exported profile wins.
export FASTRTPS_DEFAULT_PROFILES_FILE="${FASTRTPS_DEFAULT_PROFILES_FILE:-$_sqpd_root/ros2_ws/src/sqpd_bringup/config/fastdds.xml}"
# shellcheck disable=SC1091
COLCON_CURRENT_PREFIX="$_sqpd_root/ros2_ws/install" . "$_sqpd_root/ros2_ws/install/local_setup.sh"
# ament_python executables land in install/<pkg>/lib/<pkg>/ (where `ros2 run` looks); put them on PATH too.
for _sqpd_pkg in "$_sqpd_root"/ros2_ws/install/*/; do
  _sqpd_bin="${_sqpd_pkg}lib/$(basename "$_sqpd_pkg")"
  [ -d "$_sqpd_bin" ] || continue
  case ":$PATH:" in *":$_sqpd_bin:"*) ;; *) PATH="$_sqpd_bin:$PATH" ;; esac
done
export PATH SQPD_ROOT="$_sqpd_root"
unset _sqpd_root _sqpd_bin _sqpd_pkg
