"""The names of a saved policy's two files, in one place that imports nothing heavy: the
results layer finds, hashes and checks them without importing torch (``dmfbench report`` and
``status`` read folders; only training and evaluation need the tensors)."""

WEIGHTS = "model.safetensors"  # the policy's tensors (safetensors: no pickle)
META = "model.json"  # what built them: method, variant, first fused layer, normaliser clip
