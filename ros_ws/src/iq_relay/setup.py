from setuptools import find_packages, setup

package_name = "iq_relay"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", ["config/lab_relays.yaml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    description="Protection relay elements (TD21 incremental-quantity distance, quadrilateral distance), relay nodes, comparison logger, MCAP recorder and replay",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "td21_relay = iq_relay.nodes.relay:td21_main",
            "quad_relay = iq_relay.nodes.relay:quad_main",
            "comparison_logger = iq_relay.nodes.logger:main",
            "mcap_recorder = iq_relay.nodes.recorder:main",
            "replay_node = iq_relay.nodes.replay:main",
            "replay = iq_relay.replay:main",
            "comtrade = iq_relay.comtrade.__main__:main",
            "settings = iq_relay.settings_file:main",
            "sv_monitor = iq_relay.sv_monitor:main",
            "sv_subscriber = iq_relay.nodes.sv_subscriber:main",
            "goose_publisher = iq_relay.nodes.goose_publisher:main",
            "pcap_recorder = iq_relay.nodes.pcap_recorder:main",
        ],
    },
)
