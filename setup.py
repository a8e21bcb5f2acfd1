"""Packaging that pyproject.toml cannot say: the checkout's top-level folders are installed as
sub-packages of one ``angvel`` namespace (``instrument/`` → ``angvel.instrument``, and likewise
``drivers``, ``gui``, ``models``), so nothing generic lands at the top of site-packages.

Everything else (metadata, dependencies, extras, entry points, package data) is in pyproject.toml.
"""

from setuptools import find_packages, setup

#: The checkout's folders that are installed, each as ``angvel.<folder>``.
TOP_LEVEL = ("instrument", "drivers", "gui", "models")

packages = ["angvel." + name for name in find_packages(include=[f"{t}*" for t in TOP_LEVEL])]
setup(
    packages=packages,
    package_dir={f"angvel.{t}": t for t in TOP_LEVEL},
)
