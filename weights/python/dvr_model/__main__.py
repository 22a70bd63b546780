import sys

from dvr_model.gguf import main

sys.exit(main(sys.argv))
