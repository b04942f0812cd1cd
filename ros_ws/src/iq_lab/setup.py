from setuptools import find_packages, setup

package_name = "iq_lab"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    description="The lab around the IED",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "run = iq_lab.graph:main",
            "sweep = iq_lab.sweep:main",
            "report = iq_lab.report:main",
            "maps = iq_lab.maps:main",
            "sensitivity = iq_lab.sensitivity:main",
        ],
    },
)
