# surface_following on a real ROS 2 Jazzy install.
#
#   docker build -t surface_following -f docker/Dockerfile .
#   docker run --rm -it surface_following ros2 run surface_following experiment
#
# Not built by CI: the development machines have no container engine (docs/real-jazzy.md).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# What ros-base lacks: the simulator, bag I/O and plotting (Python wheels), colcon's
# test-result verb and pytest come with ros-base's python3-colcon-common-extensions.
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip python3-venv python3-numpy \
       python3-matplotlib python3-yaml python3-pytest ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY requirements.lock /ws/requirements.lock
RUN python3 -m venv --system-site-packages /opt/sf-venv \
    && grep -E '^(pybullet|rosbags|mcap|ruff|lz4|zstandard|ruamel)' requirements.lock \
       > /tmp/extra.txt \
    && /opt/sf-venv/bin/pip install --no-cache-dir -r /tmp/extra.txt
ENV PATH=/opt/sf-venv/bin:$PATH

COPY . /ws
RUN source /opt/ros/jazzy/setup.bash && colcon build

# ros2 run surface_following experiment  (and the other executables, docs/running.md)
RUN printf 'source /opt/ros/jazzy/setup.bash\nsource /ws/install/setup.bash\n' >> /root/.bashrc
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
CMD ["bash", "-lc", "source /opt/ros/jazzy/setup.bash && source /ws/install/setup.bash && ros2 run surface_following experiment"]
