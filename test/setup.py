from setuptools import setup

package_name = "surface_following_tests"

# A test-only package: it installs nothing but its marker, so that `colcon test` runs the
# workspace's cross-package tests in this directory together with every package's own.
setup(
    name=package_name,
    version="0.1.0",
    packages=[],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="surface_following maintainers",
    maintainer_email="maintainers@surface-following.dev",
    description="Cross-package integration tests of the surface_following workspace.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
)
