"""ament_python package of the SQPD cell nodes; executables land in lib/sqpd_ros/ (ros2 run)."""

from setuptools import find_packages, setup

PACKAGE = "sqpd_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SQPD cell maintainers",
    maintainer_email="dev@sqpd.invalid",
    description="SQPD cell nodes: thin adapters from ROS 2 messages to sqpd_core calls and back.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "cell = sqpd_ros.cell:main",
            "cloud_preprocessor = sqpd_ros.cloud_preprocessor:main",
            "dynamics_server = sqpd_ros.dynamics_server:main",
            "live_view = sqpd_ros.live_view:main",
            "mpc_planner = sqpd_ros.mpc_planner:main",
            "push_executor = sqpd_ros.push_executor:main",
            "recognition = sqpd_ros.recognition_node:main",
            "segmentation = sqpd_ros.segmentation_node:main",
            "sim_bridge = sqpd_ros.sim_bridge_node:main",
        ],
        "sqpd.commands": [
            "bench = sqpd_ros.commands:register_bench",
            "demo = sqpd_ros.commands:register_demo",
            "record = sqpd_ros.commands:register_record",
            "task = sqpd_ros.task_command:register_task",
        ],
    },
)
