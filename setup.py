"""ament_python package mobman_ros; also installs into a plain venv with pip."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "mobman_ros"

COMMANDS = {
    "mobman-covariance": "mobman_ros.cli.covariance:main",
    "mobman-sweep": "mobman_ros.cli.sweep:main",
    "mobman-simulate": "mobman_ros.cli.simulate:main",
    "mobman-process": "mobman_ros.cli.process:main",
    "mobman-replay": "mobman_ros.cli.replay:main",
    "mobman-record": "mobman_ros.cli.record:main",
    "mobman-demo": "mobman_ros.cli.demo:main",
    "mobman-identify": "mobman_ros.cli.identify:main",
    "mobman-speed-limit": "mobman_ros.cli.speed_limit:main",
    "mobman-excitation": "mobman_ros.cli.excitation:main",
    "mobman-fleet": "mobman_ros.cli.fleet:main",
    "tip_variance": "mobman_ros.nodes.tip_variance:main",
    "identification": "mobman_ros.nodes.identification:main",
}

#: the bundled robots' URDFs, one folder each under config/
URDF_FOLDERS = sorted(folder.rstrip("/") for folder in glob("config/*/"))

setup(
    name=PACKAGE,
    version="0.1.0",
    # config/ and bags/ ship inside the Python package too (mobman_ros.config, mobman_ros.bags), so every
    # command finds a bundled model or bag by name from any directory, in a wheel as in a source tree
    packages=find_packages(exclude=["test", "test.*", "benchmarks"]) + ["mobman_ros.config", "mobman_ros.bags"],
    package_dir={"mobman_ros.config": "config", "mobman_ros.bags": "bags"},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml") + glob("config/*.rviz")),
        *[("share/" + PACKAGE + "/" + folder, glob(folder + "/*.urdf")) for folder in URDF_FOLDERS],
        ("share/" + PACKAGE + "/launch", glob("launch/*.launch.py")),
        ("share/" + PACKAGE + "/bags", glob("bags/*.mcap")),
    ],
    package_data={"mobman_ros.bag": ["share/*/msg/*.msg"], "mobman_ros.config": ["*.yaml", "*.rviz", "*/*.urdf"],
                  "mobman_ros.bags": ["*.mcap"]},
    python_requires=">=3.10",
    install_requires=["numpy>=1.24", "scipy>=1.11", "numba>=0.59", "pyyaml>=6", "matplotlib>=3.6", "setuptools",
                      "urdfdom-py>=1.2", "xacro>=1.13", "threadpoolctl>=3",
                      "rosbags>=0.10", "mcap>=1.1", "mcap-ros2-support>=0.5",
                      "lz4", "zstandard"],  # the bag reader decompresses chunks itself
    extras_require={
        "ros": [
            "ros-jazzy-rclpy", "ros-jazzy-common-interfaces", "ros-jazzy-rmw-fastrtps-cpp",
            "ros-jazzy-std-srvs",
        ],
        # a fleet's bags on Ray, its report as Parquet (mobman-fleet); nothing else imports them
        "fleet": ["ray>=2.9", "pyarrow>=14"],
        # pin: pinocchio, the independent reference of the spatial rigid-body terms (tests only)
        "test": ["pytest>=7", "rosbags>=0.10", "colcon-common-extensions", "ros-jazzy-ament-package",
                 "hypothesis>=6", "pin>=3", "pytest-xdist>=3"],
    },
    zip_safe=True,
    maintainer="mobman_ros maintainers",
    maintainer_email="maintainers@mobman-ros.invalid",
    description="Tip vibration covariance of flexible mobile manipulators for ROS 2",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in COMMANDS.items()]},
)
