# surface_following on a real ROS 2 Jazzy install.
#
#   docker build -t surface_following -f docker/Dockerfile .
#   mkdir -p bags && docker run --rm -it -v "$PWD/bags:/ws/bags" surface_following
#       (the paper's sweep, the container's command; its bags and report land in ./bags)
#   docker run --rm -it surface_following ros2 launch surface_following paper.launch.py zeta_mm:=2.5
#
# Not built by CI: the development machines have no container engine (docs/real-jazzy.md).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# What ros-base lacks: the simulator, bag I/O and plotting (Python wheels), colcon's
# test-result verb and pytest come with ros-base's python3-colcon-common-extensions.
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-pip python3-venv python3-numpy \
       python3-matplotlib python3-scipy python3-yaml python3-pytest \
       ros-jazzy-rosbag2-storage-mcap \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY requirements.lock /ws/requirements.lock
RUN python3 -m venv --system-site-packages /opt/sf-venv \
    && grep -E '^(pybullet|rosbags|mcap|ruff|lz4|zstandard|ruamel)' requirements.lock \
       > /tmp/extra.txt \
    && /opt/sf-venv/bin/pip install --no-cache-dir -r /tmp/extra.txt
ENV PATH=/opt/sf-venv/bin:$PATH

COPY . /ws
# colcon through the venv's python: the executables' shebang is the python that built them,
# and only the venv's sees pybullet, rosbags and mcap
RUN source /opt/ros/jazzy/setup.bash && python3 -m colcon build

# ros2 run surface_following experiment  (and the other executables, docs/running.md)
RUN printf 'source /opt/ros/jazzy/setup.bash\nsource /ws/install/setup.bash\n' >> /root/.bashrc
# Every command given to `docker run` sees the workspace (ros:jazzy's own entrypoint sources
# only /opt/ros/jazzy, so `ros2 run surface_following …` would not find the package).
RUN printf '%s\n' '#!/bin/bash' 'set -e' 'source /opt/ros/jazzy/setup.bash --' \
       'source /ws/install/setup.bash --' 'exec "$@"' > /sf_entrypoint.sh \
    && chmod +x /sf_entrypoint.sh
ENV ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
# The sweep writes to /ws/bags (WORKDIR /ws, experiment's --bags): mount a host directory
# there, or the bags go with the container.
VOLUME ["/ws/bags"]
ENTRYPOINT ["/sf_entrypoint.sh"]
CMD ["ros2", "run", "surface_following", "experiment", "--bags", "/ws/bags"]
