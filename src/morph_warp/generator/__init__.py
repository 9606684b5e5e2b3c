"""Motion generators for the Morph loop: the interface, the built-in text-conditioned diffusion model
(pretrained on the procedural source with artifacts), fine-tuning on refined motions (stage 2), and
adapters for external generators (a command template, a directory of outputs).

Modules: ``interface`` (what the loop needs), ``features`` (joint features the built-in model
learns), ``text`` (hashed caption tokens), ``model`` (network and diffusion), ``builtin`` (the
generator: sample, save, load), ``training`` (the denoising-MSE steps), ``pretrain``, ``finetune``,
``conditions`` (procedural captions, prompt files), ``external``. Importing this package imports
neither torch nor the simulator; import the modules you use.
"""
