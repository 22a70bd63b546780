"""python3 -m dvr_model FILE                 print a model file's metadata and tensor directory
python3 -m dvr_model export-e2e ...        export the E2E branch with seeded weights
python3 -m dvr_model scene ...             render the sample scene for a config's camera rig
python3 -m dvr_model golden ...            run the reference on the sample scene, store outputs
python3 -m dvr_model export-vla ...        export the VLA branch with seeded weights
python3 -m dvr_model export ...            export both branches (or either) into one file
python3 -m dvr_model convert-hf ...        convert CLIP / LLaVA / Vicuna safetensors (VLA branch)
python3 -m dvr_model golden-vla ...        run the VLA reference on the sample scene, store outputs
python3 -m dvr_model golden-reseal DIR...  rewrite golden files in the current model-file format
python3 -m dvr_model bench-reference ...   time the E2E reference's forward pass on a scene
(`python3 -m dvr_model COMMAND --help` for the options.)"""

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


sys.exit(_main(sys.argv))
