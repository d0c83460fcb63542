"""Installs the SQPD cell's parameter files, launch files and RViz config into share/sqpd_bringup,
and the sqpd_bringup Python package (the node graph the launch files start)."""

from glob import glob

from setuptools import setup

PACKAGE = "sqpd_bringup"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=[PACKAGE],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/rviz", glob("rviz/*.rviz")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="SQPD cell maintainers",
    maintainer_email="dev@sqpd.invalid",
    description="Parameter YAML, launch files and RViz config of the SQPD cell.",
    license="Apache-2.0",
)
