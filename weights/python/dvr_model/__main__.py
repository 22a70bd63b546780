"""scripts/dvr-model FILE                 print a model file's metadata and tensor directory
scripts/dvr-model export-e2e ...        export the E2E branch with seeded weights
scripts/dvr-model scene ...             render the sample scene for a config's camera rig
scripts/dvr-model golden ...            run the reference on the sample scene, store outputs
scripts/dvr-model export-vla ...        export the VLA branch with seeded weights
scripts/dvr-model export ...            export both branches (or either) into one file
scripts/dvr-model convert-hf ...        convert CLIP / LLaVA / Vicuna safetensors (VLA branch)
scripts/dvr-model golden-vla ...        run the VLA reference on the sample scene, store outputs
scripts/dvr-model golden-reseal DIR...  rewrite golden files in the current model-file format
scripts/dvr-model bench-reference ...   time the E2E reference's forward pass on a scene
(`scripts/dvr-model COMMAND --help` for the options.)

A failure prints one line, `dvr_model: error: ...`, and exits with status 2; --debug (anywhere
on the command line) shows the Python traceback instead."""

import sys


def _main(argv):
    commands = {
        "export-e2e": lambda: __import__("dvr_model.export_e2e", fromlist=["main"]).main,
        "scene": lambda: __import__("dvr_model.scene", fromlist=["main"]).main,
        "golden": lambda: __import__("dvr_model.golden", fromlist=["main"]).main,
        "export-vla": lambda: __import__("dvr_model.export_vla", fromlist=["main"]).main,
        "export": lambda: __import__("dvr_model.export", fromlist=["main"]).main,
        "convert-hf": lambda: __import__("dvr_model.convert_hf", fromlist=["main"]).main,
        "golden-vla": lambda: __import__("dvr_model.golden_vla", fromlist=["main"]).main,
        "golden-reseal": lambda: __import__("dvr_model.golden_reseal", fromlist=["main"]).main,
        "bench-reference": lambda: __import__("dvr_model.bench_reference", fromlist=["main"]).main,
    }
    if len(argv) >= 2 and argv[1] in commands:
        return commands[argv[1]]()(argv[2:])
    if len(argv) == 2 and argv[1] in ("-h", "--help"):
        print(__doc__)
        return 0
    from dvr_model.gguf import main
    return main(argv)


def error_line(e):
    """One line naming the problem: OSError's file and reason, otherwise the message."""
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.filename}: {e.strerror}" if e.filename else e.strerror
    elif isinstance(e, KeyError) and len(e.args) == 1:
        text = str(e.args[0])
    else:
        text = str(e) or type(e).__name__
    return "dvr_model: error: " + " ".join(text.split())


class UsageError(ValueError):
    pass


def _usage_error(parser, message):
    # argparse would print its usage block first; the one-line form points to --help instead.
    raise UsageError(f"{parser.prog}: {message} (--help lists the options)")


def run(argv):
    import argparse
    debug = "--debug" in argv[1:]
    argv = [a for a in argv if a != "--debug"] if debug else argv
    argparse.ArgumentParser.error = _usage_error
    try:
        return _main(argv)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as e:  # noqa: BLE001 - every failure is reported the same way
        if debug:
            raise
        print(error_line(e), file=sys.stderr)
        return 2


sys.exit(run(sys.argv))
