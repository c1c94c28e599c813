"""Networks, training, evaluation and inference (torch; no rclpy).

- ``unet``        the UNet (ProxMaP's generator) and the PatchGAN discriminator
- ``variants``    ProxMaP and the paper's variants; the shared pre/post-processing
- ``checkpoint``  model files: state_dict + JSON config
- ``inference``   ``GridPredictor`` for one grid at a time (the predictor node uses it)
- ``training``    ``train()``: one function for every variant, CPU, CUDA or torchrun/DDP
- ``pairs``       training pairs: loading a dataset, shuffled and augmented batches
- ``losses``      the loss terms (discriminative, pix2pix) and their class balance
- ``distributed`` the collective calls of a torchrun run (no-ops in one process)
- ``train_log``   a run's ``log.csv`` and loss curves
- ``metrics``     the paper's evaluation cells, confusion matrices, P/R/F1, baseline fills
- ``cards``       model cards, and the command line that writes them and docs/results.md
- ``results_page`` docs/results.md from the evaluation JSON and the model files
"""
