# rosdep keys that ros/rosdistro does not define (checked against rosdep/python.yaml):
# the PyPI packages skewed_imu_fdi needs that have no python3-* key there. Register them
# once, then `rosdep install` resolves every dependency of package.xml:
#
#   echo "yaml file://$(pwd)/rosdep/skewed_imu_fdi.yaml" | \
#     sudo tee /etc/ros/rosdep/sources.list.d/50-skewed-imu-fdi.list
#   rosdep update
#   rosdep install --from-paths src --ignore-src -y
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-threadpoolctl:
  debian: [python3-threadpoolctl]
  ubuntu: [python3-threadpoolctl]
python3-distributed:
  debian: [python3-distributed]
  ubuntu: [python3-distributed]
