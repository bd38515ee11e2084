"""Builds the C evaluation kernel, the C closed loop (vmdsl._batch) and the food cutting kernel; everything else is in pyproject.toml."""
from setuptools import Extension, setup

setup(
    ext_modules=[
        Extension(
            "vmdsl._kernel",
            sources=["vmdsl/_kernel.c", "vmdsl/kernel/vm.c"],
            depends=["vmdsl/kernel/vm.h", "vmdsl/kernel/vm_table.h", "vmdsl/kernel/laws.h"],
            include_dirs=["vmdsl"],
            # -ffp-contract=off: no fused multiply-adds, so every build (and a host's) computes the same bits
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
        ),
        Extension(
            "vmdsl._batch",
            sources=["vmdsl/_batch.c", "vmdsl/kernel/vm.c"],
            depends=["vmdsl/kernel/vm.h", "vmdsl/kernel/vm_table.h", "vmdsl/kernel/laws.h"],
            include_dirs=["vmdsl"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            libraries=["dl"],
        ),
        Extension(
            "vmdsl._food",
            sources=["vmdsl/food/_food.c"],
            extra_compile_args=["-O3", "-std=c99", "-ffp-contract=off"],
            libraries=["dl"],  # the plant coupling finds MuJoCo's mj_step1 & co. with dlopen
        ),
    ]
)
