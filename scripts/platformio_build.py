"""PlatformIO extra script (`extra_scripts = pre:scripts/platformio_build.py` in platformio.ini):
what firmware/Makefile does that an ini file cannot say.

1. `-mrelax` on the link line only. build_flags puts every `-m` option on the compile lines
   (where avr-gcc passes it to the assembler as -mlink-relax); the Makefile gives it to the link,
   where the driver passes --relax to ld and the LTO back end assembles with it.
2. The generated controller without `-flto`. The Makefile compiles the firmware's own files
   with LTO (the image stays under 16 KB) and the generated kappa_controller*.c as is, so its
   cycles per step are the ones `kappa bench` measures; build_flags apply to every source.
   A build middleware compiles that one file with the same flags less -flto.
3. The controller linked after the firmware's objects, as the Makefile's `$(OBJS) -lm` does.
   PlatformIO sorts its sources by path (../generated/ before app.c), and the order decides
   which calls into the soft-float library -mrelax can shorten: with the controller first the
   image was 154 bytes longer (kappa_derive alone 108: 54 CALLs left unshortened, a cycle each).
With these the image is the Makefile's byte for byte (tests/firmware/test_platformio.py).
"""

Import("env")  # noqa: F821 (SCons gives extra scripts Import)

program_env = env  # noqa: F821 (the environment that links firmware.elf)
program_env.Append(LINKFLAGS=["-mrelax"])


def controller_without_lto(env, node):
    """The generated controller's object: the environment's compile flags less -flto; put on the
    link line after the objects (a node in LIBS goes there as it is, before -lm) instead of in
    PlatformIO's sorted list of them."""
    objects = env.Object(node, CCFLAGS=[flag for flag in env["CCFLAGS"] if flag != "-flto"])
    program_env.Prepend(LIBS=objects)
    return None


program_env.AddBuildMiddleware(controller_without_lto, "*/generated/kappa_controller*.c")
