from glob import glob

from setuptools import setup

package_name = "surface_following_description"

setup(
    name=package_name,
    version="0.1.0",
    packages=[],
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/urdf", glob("urdf/*.urdf")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="surface_following maintainers",
    maintainer_email="maintainers@surface-following.dev",
    description="URDF of the two-link direct-drive arm and the wall fixture.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
)
