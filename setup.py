# Installs the Python package under src/uwb_novelty_ekf (catkin_python_setup).
from setuptools import setup
from catkin_pkg.python_setup import generate_distutils_setup

setup(**generate_distutils_setup(packages=["uwb_novelty_ekf"], package_dir={"": "src"}))
