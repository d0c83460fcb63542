"""ament_python package of the real cell's gripper adapter; its executable lands in
lib/sqpd_franka_adapter/ (ros2 run / launch)."""

from glob import glob

from setuptools import setup

PACKAGE = "sqpd_franka_adapter"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SQPD cell maintainers",
    maintainer_email="dev@sqpd.invalid",
    description="The cell's MoveGripper action served by franka_gripper's move and grasp.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "gripper_adapter = sqpd_franka_adapter.gripper_adapter:main",
        ],
    },
)
