"""Build and install swarm_sim (ament_python; also pip-installable)."""
from setuptools import find_packages, setup

package_name = 'swarm_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    package_data={package_name: ['py.typed', 'scenarios/*.yaml']},
    # Python dependencies are pinned in the top-level requirements.txt (pip) and declared
    # in package.xml (rosdep); ament_python packages list only setuptools here.
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='SwarmCarry developers',
    maintainer_email='dev@swarmcarry.org',
    description=(
        'SwarmCarry simulator: ground truth, noise models (Eq. 1-2), the 6-PPSS load (Sec'
        '. IV), scenarios, studies and bag tools.'
    ),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = swarm_sim.sim_node:main',
            'run_scenario = swarm_sim.run_scenario:main',
            'replay = swarm_sim.replay:main',
            'record = swarm_sim.record:main',
            'validate = swarm_sim.validate:main',
            'heading_study = swarm_sim.heading_study:main',
            'localization_study = swarm_sim.localization_study:main',
            'paper_figures = swarm_sim.paper_figures:main',
        ],
    },
)
