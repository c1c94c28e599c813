"""ament_python package: `colcon build` on a ROS 2 Jazzy install, or `pip install -e .` in a venv.

Dependencies are pinned in requirements.txt (pip) and declared by rosdep key in package.xml
(colcon); install_requires stays minimal so colcon never tries to pip-install ROS itself.
"""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "proxmap_ros"


def bag_data_files():
    """One data_files entry per bundled rosbag2 directory (metadata.yaml + .mcap)."""
    entries = []
    for bag in sorted(glob("bags/*/metadata.yaml")):
        directory = bag.rsplit("/", 1)[0]
        entries.append((f"share/{PACKAGE}/{directory}", sorted(glob(f"{directory}/*"))))
    extras = sorted(glob("bags/*.npz") + glob("bags/*.json") + glob("bags/*.md"))
    if extras:
        entries.append((f"share/{PACKAGE}/bags", extras))
    return entries


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    package_data={PACKAGE: ["py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (
            f"share/{PACKAGE}/models",
            glob("models/*.pt") + glob("models/*.md") + glob("models/*.onnx"),
        ),
    ]
    + bag_data_files(),
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="proxmap_ros developers",
    maintainer_email="proxmap@example.com",
    description="ProxMaP proximal occupancy prediction and speed governing for ROS 2",
    license="MIT",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "occupancy_mapper = proxmap_ros.nodes.occupancy_mapper:main",
            "predictor = proxmap_ros.nodes.predictor:main",
            "speed_governor = proxmap_ros.nodes.speed_governor:main",
            "sim_robot = proxmap_ros.nodes.sim_robot:main",
            "proxmap = proxmap_ros.cli.main:main",
        ],
    },
)
