from setuptools import find_packages, setup

package_name = "surface_following_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["py.typed"]},  # PEP 561: the annotations are checked
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools", "numpy"],
    zip_safe=True,
    maintainer="surface_following maintainers",
    maintainer_email="maintainers@surface-following.dev",
    description="ROS-free core of the surface-following contact-transition controller.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "mypy"]},
)
