#!/usr/bin/env python3
"""Turns MVDream's torch checkpoint (sd-v2.1-base-4view.pt) into an Articulate3D model directory.

    convert_checkpoint.py CHECKPOINT.pt --vocab bpe_simple_vocab_16e6.txt.gz --out DIR
                          [--config model.json] [--dtype f32|f16|bf16] [--drop-unused] [--force]
    convert_checkpoint.py --check PATH [--config model.json]

The model directory (docs/models.md, "The model directory") holds model.json (the architecture,
mirroring the params of MVDream's configs/sd-v2-base.yaml), weights.safetensors (every tensor under the checkpoint's own
key names) and the CLIP BPE vocabulary. Every key and shape is validated against the architecture
that model.json describes before anything is written. --check lists the keys, shapes and dtypes of
a model directory, a .safetensors file or a .pt checkpoint and names every missing, unexpected or
mis-shaped key (exit status 1 when a key is missing or mis-shaped or the file is malformed).

Needs Python 3 and torch (Debian: python3-torch) to read the .pt file; nothing else.
"""
import argparse
import copy
import gzip
import hashlib
import json
import os
import shutil
import struct
import sys
import tempfile

# sd-v2.1-base-4view: MVDream's configs/sd-v2-base.yaml params, in model.json's schema.
FULL_CONFIG = {
    "unet": {
        "image_size": 32, "in_channels": 4, "out_channels": 4, "model_channels": 320,
        "attention_resolutions": [4, 2, 1], "num_res_blocks": 2, "channel_mult": [1, 2, 4, 4],
        "num_head_channels": 64, "use_spatial_transformer": True,
        "use_linear_in_transformer": True, "transformer_depth": 1, "context_dim": 1024,
        "use_checkpoint": False, "legacy": False, "camera_dim": 16,
    },
    "vae": {
        "embed_dim": 4,
        "ddconfig": {
            "double_z": True, "z_channels": 4, "resolution": 256, "in_channels": 3, "out_ch": 3,
            "ch": 128, "ch_mult": [1, 2, 4, 4], "num_res_blocks": 2, "attn_resolutions": [],
            "dropout": 0.0,
        },
    },
    "text": {"width": 1024, "heads": 16, "layers": 24, "context_length": 77, "vocab_size": 49408,
             "layer": "penultimate"},
    "schedule": {"linear_start": 0.00085, "linear_end": 0.012, "timesteps": 1000,
                 "scale_factor": 0.18215},
}

VOCAB_FILE = "bpe_simple_vocab_16e6.txt.gz"
# open_clip v2.7.0 src/open_clip/bpe_simple_vocab_16e6.txt.gz (the same blob as openai/CLIP's).
VOCAB_SHA256 = "924691ac288e54409236115652ad4aa250f48203de50a9e4722a6ecd48d6804a"
VOCAB_MERGES = 49152 - 256 - 2

UNET = "model.diffusion_model."
VAE = "first_stage_model."
TEXT = "cond_stage_model.model."
SCHEDULE_BUFFERS = [
    "betas", "alphas_cumprod", "alphas_cumprod_prev", "sqrt_alphas_cumprod",
    "sqrt_one_minus_alphas_cumprod", "log_one_minus_alphas_cumprod", "sqrt_recip_alphas_cumprod",
    "sqrt_recipm1_alphas_cumprod", "posterior_variance", "posterior_log_variance_clipped",
    "posterior_mean_coef1", "posterior_mean_coef2",
]

# safetensors dtype names ↔ (bytes per element, torch dtype name)
DTYPES = {"F64": 8, "F32": 4, "F16": 2, "BF16": 2, "I64": 8, "I32": 4, "I16": 2, "I8": 1,
          "U8": 1, "BOOL": 1}


class ConversionError(Exception):
    """A problem with the user's input, reported as one clear message and exit status 1."""


# ---------------------------------------------------------------------------------------------
# The architecture: every key and shape a model.json implies (docs/diffusion.md, "Checkpoint keys")

def _add(keys, name, shape):
    keys[name] = tuple(int(s) for s in shape)


def _linear(keys, prefix, out_dim, in_dim, bias=True):
    _add(keys, prefix + ".weight", (out_dim, in_dim))
    if bias:
        _add(keys, prefix + ".bias", (out_dim,))


def _conv(keys, prefix, out_ch, in_ch, k):
    _add(keys, prefix + ".weight", (out_ch, in_ch, k, k))
    _add(keys, prefix + ".bias", (out_ch,))


def _norm(keys, prefix, ch):
    _add(keys, prefix + ".weight", (ch,))
    _add(keys, prefix + ".bias", (ch,))


def _unet_resblock(keys, p, cin, cout, emb):
    _norm(keys, p + "in_layers.0", cin)
    _conv(keys, p + "in_layers.2", cout, cin, 3)
    _linear(keys, p + "emb_layers.1", cout, emb)
    _norm(keys, p + "out_layers.0", cout)
    _conv(keys, p + "out_layers.3", cout, cout, 3)
    if cin != cout:
        _conv(keys, p + "skip_connection", cout, cin, 1)


def _unet_transformer(keys, p, ch, context_dim, depth):
    _norm(keys, p + "norm", ch)
    _linear(keys, p + "proj_in", ch, ch)
    for d in range(depth):
        t = f"{p}transformer_blocks.{d}."
        for q in ("to_q", "to_k", "to_v"):
            _linear(keys, t + "attn1." + q, ch, ch, bias=False)
        _linear(keys, t + "attn1.to_out.0", ch, ch)
        _linear(keys, t + "attn2.to_q", ch, ch, bias=False)
        _linear(keys, t + "attn2.to_k", ch, context_dim, bias=False)
        _linear(keys, t + "attn2.to_v", ch, context_dim, bias=False)
        _linear(keys, t + "attn2.to_out.0", ch, ch)
        _linear(keys, t + "ff.net.0.proj", 8 * ch, ch)
        _linear(keys, t + "ff.net.2", ch, 4 * ch)
        for n in ("norm1", "norm2", "norm3"):
            _norm(keys, t + n, ch)
    _linear(keys, p + "proj_out", ch, ch)


def unet_keys(u):
    keys = {}
    mc = u["model_channels"]
    emb = 4 * mc
    attn = set(u["attention_resolutions"])
    nrb = u["num_res_blocks"]
    mult = u["channel_mult"]
    depth = u.get("transformer_depth", 1)
    ctx = u["context_dim"]
    if not isinstance(depth, int):
        raise ConversionError("unet.transformer_depth must be one integer (per-level lists are not supported)")
    if not u.get("use_linear_in_transformer", False):
        raise ConversionError("unet.use_linear_in_transformer must be true (MVDream's setting)")
    _linear(keys, UNET + "time_embed.0", emb, mc)
    _linear(keys, UNET + "time_embed.2", emb, emb)
    if u.get("camera_dim"):
        _linear(keys, UNET + "camera_embed.0", emb, u["camera_dim"])
        _linear(keys, UNET + "camera_embed.2", emb, emb)
    _conv(keys, UNET + "input_blocks.0.0", mc, u["in_channels"], 3)
    ch, ds, skips, block = mc, 1, [mc], 1
    for level, m in enumerate(mult):
        for _ in range(nrb):
            p = f"{UNET}input_blocks.{block}."
            _unet_resblock(keys, p + "0.", ch, m * mc, emb)
            ch = m * mc
            if ds in attn:
                _unet_transformer(keys, p + "1.", ch, ctx, depth)
            skips.append(ch)
            block += 1
        if level != len(mult) - 1:
            _conv(keys, f"{UNET}input_blocks.{block}.0.op", ch, ch, 3)
            skips.append(ch)
            block += 1
            ds *= 2
    _unet_resblock(keys, UNET + "middle_block.0.", ch, ch, emb)
    _unet_transformer(keys, UNET + "middle_block.1.", ch, ctx, depth)
    _unet_resblock(keys, UNET + "middle_block.2.", ch, ch, emb)
    block = 0
    for level in reversed(range(len(mult))):
        m = mult[level]
        for i in range(nrb + 1):
            p = f"{UNET}output_blocks.{block}."
            _unet_resblock(keys, p + "0.", ch + skips.pop(), m * mc, emb)
            ch = m * mc
            sub = 1
            if ds in attn:
                _unet_transformer(keys, f"{p}{sub}.", ch, ctx, depth)
                sub += 1
            if level > 0 and i == nrb:
                _conv(keys, f"{p}{sub}.conv", ch, ch, 3)
                ds //= 2
            block += 1
    _norm(keys, UNET + "out.0", ch)
    _conv(keys, UNET + "out.2", u["out_channels"], ch, 3)
    return keys


def _vae_resnet(keys, p, cin, cout):
    _norm(keys, p + "norm1", cin)
    _conv(keys, p + "conv1", cout, cin, 3)
    _norm(keys, p + "norm2", cout)
    _conv(keys, p + "conv2", cout, cout, 3)
    if cin != cout:
        _conv(keys, p + "nin_shortcut", cout, cin, 1)


def _vae_attention(keys, p, ch):
    _norm(keys, p + "norm", ch)
    for n in ("q", "k", "v", "proj_out"):
        _conv(keys, p + n, ch, ch, 1)


def vae_keys(v):
    keys = {}
    d = v["ddconfig"]
    ch, mult, nrb = d["ch"], d["ch_mult"], d["num_res_blocks"]
    attn = set(d.get("attn_resolutions", []))
    z = d["z_channels"]
    levels = len(mult)
    e = VAE + "encoder."
    _conv(keys, e + "conv_in", ch, d["in_channels"], 3)
    res = d["resolution"]
    block_in = ch
    for i, m in enumerate(mult):
        block_in = ch * ([1] + list(mult))[i]
        for b in range(nrb):
            _vae_resnet(keys, f"{e}down.{i}.block.{b}.", block_in, ch * m)
            block_in = ch * m
            if res in attn:
                _vae_attention(keys, f"{e}down.{i}.attn.{b}.", block_in)
        if i != levels - 1:
            _conv(keys, f"{e}down.{i}.downsample.conv", block_in, block_in, 3)
            res //= 2
    _vae_resnet(keys, e + "mid.block_1.", block_in, block_in)
    _vae_attention(keys, e + "mid.attn_1.", block_in)
    _vae_resnet(keys, e + "mid.block_2.", block_in, block_in)
    _norm(keys, e + "norm_out", block_in)
    _conv(keys, e + "conv_out", 2 * z if d.get("double_z", True) else z, block_in, 3)

    dec = VAE + "decoder."
    block_in = ch * mult[-1]
    res = d["resolution"] // 2 ** (levels - 1)
    _conv(keys, dec + "conv_in", block_in, z, 3)
    _vae_resnet(keys, dec + "mid.block_1.", block_in, block_in)
    _vae_attention(keys, dec + "mid.attn_1.", block_in)
    _vae_resnet(keys, dec + "mid.block_2.", block_in, block_in)
    for i in reversed(range(levels)):
        for b in range(nrb + 1):
            _vae_resnet(keys, f"{dec}up.{i}.block.{b}.", block_in, ch * mult[i])
            block_in = ch * mult[i]
            if res in attn:
                _vae_attention(keys, f"{dec}up.{i}.attn.{b}.", block_in)
        if i != 0:
            _conv(keys, f"{dec}up.{i}.upsample.conv", block_in, block_in, 3)
            res *= 2
    _norm(keys, dec + "norm_out", block_in)
    _conv(keys, dec + "conv_out", d["out_ch"], block_in, 3)

    _conv(keys, VAE + "quant_conv", 2 * v["embed_dim"], 2 * z, 1)
    _conv(keys, VAE + "post_quant_conv", z, v["embed_dim"], 1)
    return keys


def text_keys(t):
    keys = {}
    w = t["width"]
    _add(keys, TEXT + "token_embedding.weight", (t["vocab_size"], w))
    _add(keys, TEXT + "positional_embedding", (t["context_length"], w))
    for i in range(t["layers"]):
        p = f"{TEXT}transformer.resblocks.{i}."
        _norm(keys, p + "ln_1", w)
        _add(keys, p + "attn.in_proj_weight", (3 * w, w))
        _add(keys, p + "attn.in_proj_bias", (3 * w,))
        _linear(keys, p + "attn.out_proj", w, w)
        _norm(keys, p + "ln_2", w)
        _linear(keys, p + "mlp.c_fc", 4 * w, w)
        _linear(keys, p + "mlp.c_proj", w, 4 * w)
    _norm(keys, TEXT + "ln_final", w)
    _add(keys, TEXT + "text_projection", (w, t.get("embed_dim", w)))
    _add(keys, TEXT + "logit_scale", ())
    return keys


def expected_keys(config):
    """Every key of a strict LatentDiffusionInterface state_dict for this config, with its shape."""
    try:
        keys = {}
        keys.update(unet_keys(config["unet"]))
        keys.update(vae_keys(config["vae"]))
        keys.update(text_keys(config["text"]))
        for name in SCHEDULE_BUFFERS:
            _add(keys, name, (config["schedule"]["timesteps"],))
        return keys
    except (KeyError, TypeError) as e:
        raise ConversionError(f"model config lacks or mistypes field {e}") from None


def unused_at_inference(name, config):
    """Keys in the checkpoint that inference never reads (docs/diffusion.md, "Checkpoint keys")."""
    if name in SCHEDULE_BUFFERS:
        return True
    if name in (TEXT + "text_projection", TEXT + "logit_scale"):
        return True
    prefix = TEXT + "transformer.resblocks."
    if name.startswith(prefix) and config["text"].get("layer", "penultimate") == "penultimate":
        return int(name[len(prefix):].split(".")[0]) >= config["text"]["layers"] - 1
    return False


def validate(found, config):
    """found: name → shape. Returns (missing, unexpected, misshaped [(name, found, expected)])."""
    expected = expected_keys(config)
    missing = [k for k in expected if k not in found]
    unexpected = [k for k in found if k not in expected]
    misshaped = [(k, tuple(found[k]), expected[k]) for k in expected
                 if k in found and tuple(found[k]) != expected[k]]
    return missing, unexpected, misshaped


# ---------------------------------------------------------------------------------------------
# safetensors, written and read by hand (8-byte LE header length, JSON header, raw LE data)

def _torch():
    try:
        import torch
        return torch
    except ImportError:
        raise ConversionError("this needs torch for Python 3 (Debian: apt-get install python3-torch)") from None


def safetensors_dtype(tensor):
    torch = _torch()
    names = {torch.float64: "F64", torch.float32: "F32", torch.float16: "F16",
             torch.bfloat16: "BF16", torch.int64: "I64", torch.int32: "I32", torch.int16: "I16",
             torch.int8: "I8", torch.uint8: "U8", torch.bool: "BOOL"}
    if tensor.dtype not in names:
        raise ConversionError(f"dtype {tensor.dtype} cannot be stored in safetensors")
    return names[tensor.dtype]


def _raw_bytes(tensor):
    """The tensor's little-endian bytes without an extra copy where numpy can view it."""
    torch = _torch()
    t = tensor.detach().cpu().contiguous()
    if t.dtype == torch.bfloat16:
        t = t.view(torch.int16)
    if sys.byteorder != "little":
        return t.numpy().byteswap().tobytes()
    return memoryview(t.numpy()).cast("B") if t.dim() > 0 else t.numpy().tobytes()


def write_safetensors(path, named_tensors, metadata=None):
    """named_tensors: list of (name, tensor). Tensors are laid out widest element first so every
    tensor starts at a multiple of its element size (the header is padded to 8 bytes)."""
    order = sorted(range(len(named_tensors)),
                   key=lambda i: -DTYPES[safetensors_dtype(named_tensors[i][1])])
    header, offset = {}, 0
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    for i in order:
        name, t = named_tensors[i]
        if name in header:
            raise ConversionError(f"tensor name '{name}' is used twice")
        size = t.numel() * DTYPES[safetensors_dtype(t)]
        header[name] = {"dtype": safetensors_dtype(t), "shape": list(t.shape),
                        "data_offsets": [offset, offset + size]}
        offset += size
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for i in order:
            f.write(_raw_bytes(named_tensors[i][1]))


def read_safetensors_header(path):
    """Returns (entries name → {dtype, shape, data_offsets}, metadata, data_start). Validates the
    structure: header bounds, known dtypes, sizes matching shapes, contiguous in-bounds offsets."""
    size = os.path.getsize(path)
    with open(path, "rb") as f:
        if size < 8:
            raise ConversionError(f"{path}: {size} bytes is too short for a safetensors file")
        (n,) = struct.unpack("<Q", f.read(8))
        if n > size - 8 or n > 100 << 20:
            raise ConversionError(f"{path}: header length {n} does not fit the file ({size} bytes)")
        try:
            header = json.loads(f.read(n).decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise ConversionError(f"{path}: header is not JSON ({e})") from None
    if not isinstance(header, dict):
        raise ConversionError(f"{path}: header is not a JSON object")
    metadata = header.pop("__metadata__", {}) or {}
    data_start, data_size = 8 + n, size - 8 - n
    spans = []
    for name, e in header.items():
        try:
            dtype, shape, (begin, end) = e["dtype"], e["shape"], e["data_offsets"]
        except (KeyError, TypeError, ValueError):
            raise ConversionError(f"{path}: entry '{name}' lacks dtype/shape/data_offsets") from None
        if dtype not in DTYPES:
            raise ConversionError(f"{path}: '{name}' has unsupported dtype {dtype}")
        count = 1
        for s in shape:
            if not isinstance(s, int) or s < 0:
                raise ConversionError(f"{path}: '{name}' has invalid shape {shape}")
            count *= s
        if not (0 <= begin <= end <= data_size) or end - begin != count * DTYPES[dtype]:
            raise ConversionError(f"{path}: '{name}' offsets {[begin, end]} do not hold {dtype} "
                                  f"{shape} inside {data_size} data bytes")
        spans.append((begin, end, name))
    spans.sort()
    position = 0
    for begin, end, name in spans:
        if begin != position:
            raise ConversionError(f"{path}: data of '{name}' starts at {begin}, expected {position} "
                                  "(gaps or overlaps between tensors)")
        position = end
    if position != data_size:
        raise ConversionError(f"{path}: {data_size - position} trailing bytes after the last tensor")
    return header, metadata, data_start


def read_safetensors_tensor(path, name, header, data_start):
    torch = _torch()
    e = header[name]
    begin, end = e["data_offsets"]
    with open(path, "rb") as f:
        f.seek(data_start + begin)
        data = bytearray(f.read(end - begin))
    dtypes = {"F64": torch.float64, "F32": torch.float32, "F16": torch.float16,
              "BF16": torch.bfloat16, "I64": torch.int64, "I32": torch.int32, "I16": torch.int16,
              "I8": torch.int8, "U8": torch.uint8, "BOOL": torch.bool}
    if not data:
        return torch.zeros(e["shape"], dtype=dtypes[e["dtype"]])
    return torch.frombuffer(data, dtype=dtypes[e["dtype"]]).reshape(e["shape"])


# ---------------------------------------------------------------------------------------------
# Inputs

def load_checkpoint(path):
    """name → tensor from a torch checkpoint: a flat state_dict, or one under "state_dict"."""
    torch = _torch()
    if not os.path.isfile(path):
        raise ConversionError(f"checkpoint '{path}' does not exist")
    try:
        obj = torch.load(path, map_location="cpu")
    except Exception as e:  # torch raises many types for a damaged file
        raise ConversionError(f"checkpoint '{path}' cannot be read by torch.load: {e}") from None
    if isinstance(obj, dict) and isinstance(obj.get("state_dict"), dict):
        obj = obj["state_dict"]
    if not isinstance(obj, dict):
        raise ConversionError(f"checkpoint '{path}' holds a {type(obj).__name__}, not a state_dict")
    tensors = {}
    for k, v in obj.items():
        if not isinstance(v, torch.Tensor):
            raise ConversionError(f"checkpoint '{path}': entry '{k}' is a {type(v).__name__}, not a tensor")
        tensors[str(k)] = v
    return tensors


def load_config(path):
    if path is None:
        return copy.deepcopy(FULL_CONFIG)
    if os.path.isdir(path):
        path = os.path.join(path, "model.json")
    try:
        with open(path, encoding="utf-8") as f:
            config = json.load(f)
    except OSError as e:
        raise ConversionError(f"model config '{path}' cannot be read: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise ConversionError(f"model config '{path}' is not JSON: {e}") from None
    for section in ("unet", "vae", "text", "schedule"):
        if not isinstance(config.get(section), dict):
            raise ConversionError(f"model config '{path}' lacks the '{section}' section")
    return config


def sha256_of(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def check_vocab(path, allow_other):
    if not os.path.isfile(path):
        raise ConversionError(f"BPE vocabulary '{path}' does not exist")
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            lines = 0
            for _ in f:
                lines += 1
                if lines > VOCAB_MERGES:
                    break
    except (OSError, UnicodeDecodeError, EOFError) as e:
        raise ConversionError(f"BPE vocabulary '{path}' is not gzip-compressed UTF-8 text: {e}") from None
    if lines <= VOCAB_MERGES:
        raise ConversionError(f"BPE vocabulary '{path}' has {lines} lines; the CLIP tokenizer needs "
                              f"a header and {VOCAB_MERGES} merges")
    digest = sha256_of(path)
    if digest != VOCAB_SHA256 and not allow_other:
        raise ConversionError(f"BPE vocabulary '{path}' has sha256 {digest}, not the CLIP vocabulary's "
                              f"{VOCAB_SHA256} (pass --allow-other-vocab to use it anyway)")
    return digest


# ---------------------------------------------------------------------------------------------
# Commands

def _format_shape(shape):
    return "[" + ", ".join(str(s) for s in shape) + "]"


def report_problems(missing, unexpected, misshaped, origin, out):
    for k in missing:
        print(f"error: {origin}: missing key '{k}'", file=out)
    for k, found, want in misshaped:
        print(f"error: {origin}: key '{k}' has shape {_format_shape(found)}, expected "
              f"{_format_shape(want)}", file=out)
    for k in unexpected:
        print(f"warning: {origin}: unexpected key '{k}' (no module uses it)", file=out)


def convert(args):
    out = os.path.abspath(args.out)
    if os.path.exists(out) and (not os.path.isdir(out) or os.listdir(out)) and not args.force:
        raise ConversionError(f"output '{out}' exists and is not an empty directory "
                              "(pass --force to replace it)")
    config = load_config(args.config)
    expected = expected_keys(config)
    vocab_sha = check_vocab(args.vocab, args.allow_other_vocab)
    torch = _torch()
    target = {"f32": torch.float32, "f16": torch.float16, "bf16": torch.bfloat16}[args.dtype]

    print(f"reading {args.checkpoint} ...", flush=True)
    tensors = load_checkpoint(args.checkpoint)
    stored = {}
    for t in tensors.values():
        stored[str(t.dtype)] = stored.get(str(t.dtype), 0) + 1
    print(f"  {len(tensors)} tensors, stored dtypes: "
          + ", ".join(f"{n} × {d}" for d, n in sorted(stored.items())))

    missing, unexpected, misshaped = validate({k: tuple(v.shape) for k, v in tensors.items()}, config)
    report_problems(missing, unexpected, misshaped, args.checkpoint, sys.stderr)
    if missing or misshaped:
        raise ConversionError(f"{args.checkpoint} does not match the architecture of "
                              f"{args.config or 'sd-v2.1-base-4view'}: {len(missing)} missing, "
                              f"{len(misshaped)} mis-shaped key(s); nothing was written")
    if unexpected:
        print(f"  dropping {len(unexpected)} unexpected key(s) listed above "
              "(the model loader would reject them)", file=sys.stderr)

    parent = os.path.dirname(out)
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=".convert-", dir=parent)
    try:
        named, dropped = [], 0
        for name in expected:
            if args.drop_unused and unused_at_inference(name, config):
                dropped += 1
                continue
            t = tensors[name]
            if t.is_floating_point() and name not in SCHEDULE_BUFFERS:
                t = t.to(target)
            elif t.is_floating_point():
                t = t.to(torch.float32)  # schedule tables keep full precision for cross-checks
            named.append((name, t))
        metadata = {
            "format": "pt",
            "source": os.path.basename(args.checkpoint),
            "source_bytes": str(os.path.getsize(args.checkpoint)),
            "converter": "tools/convert_checkpoint.py",
            "dtype": args.dtype,
            "dropped_unused": str(dropped),
        }
        if args.source_sha256:
            metadata["source_sha256"] = args.source_sha256
        print(f"writing {len(named)} tensors ({args.dtype}) ...", flush=True)
        write_safetensors(os.path.join(staging, "weights.safetensors"), named, metadata)
        with open(os.path.join(staging, "model.json"), "w", encoding="utf-8") as f:
            json.dump(config, f, indent=2)
            f.write("\n")
        shutil.copyfile(args.vocab, os.path.join(staging, VOCAB_FILE))
        # Re-read what was written: the same validation the loader will do.
        problems = check_model_dir(staging, quiet=True)
        if problems:
            raise ConversionError("the written model directory does not validate (see above)")
        if os.path.isdir(out):
            shutil.rmtree(out)
        elif os.path.exists(out):
            os.remove(out)
        os.rename(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    size = os.path.getsize(os.path.join(out, "weights.safetensors"))
    print(f"wrote {out}: model.json, weights.safetensors ({size / 1e9:.2f} GB, {len(named)} tensors"
          + (f", {dropped} unused dropped" if dropped else "") + f"), {VOCAB_FILE} (sha256 {vocab_sha[:12]}…)")
    return 0


def list_entries(entries, out=sys.stdout):
    """entries: name → (dtype, shape)."""
    width = max((len(k) for k in entries), default=0)
    for k in sorted(entries):
        dtype, shape = entries[k]
        print(f"{k:<{width}}  {dtype:<5} {_format_shape(shape)}", file=out)


def check_model_dir(path, config_path=None, quiet=False):
    """Validates a model directory; returns the number of errors (missing/mis-shaped/malformed)."""
    out = sys.stderr
    errors = 0
    config = load_config(config_path or path)
    vocab = os.path.join(path, VOCAB_FILE)
    if not os.path.isfile(vocab):
        print(f"error: {path}: no {VOCAB_FILE}", file=out)
        errors += 1
    weights = os.path.join(path, "weights.safetensors")
    if not os.path.isfile(weights):
        print(f"error: {path}: no weights.safetensors", file=out)
        return errors + 1
    return errors + check_safetensors(weights, config, quiet)


def check_safetensors(path, config, quiet=False):
    header, metadata, _ = read_safetensors_header(path)
    entries = {k: (e["dtype"], tuple(e["shape"])) for k, e in header.items()}
    if not quiet:
        list_entries(entries)
        print(f"{len(entries)} tensors; metadata: {json.dumps(metadata, sort_keys=True)}")
    return check_found(entries, config, path, quiet)


def check_found(entries, config, origin, quiet):
    missing, unexpected, misshaped = validate({k: s for k, (_, s) in entries.items()}, config)
    # Keys a model directory may leave out on purpose (--drop-unused) are not errors there.
    optional = [k for k in missing if unused_at_inference(k, config)]
    missing = [k for k in missing if k not in optional]
    report_problems(missing, unexpected, misshaped, origin, sys.stderr)
    if not quiet:
        dtypes = {}
        for dtype, _ in entries.values():
            dtypes[dtype] = dtypes.get(dtype, 0) + 1
        print(f"dtypes: {', '.join(f'{n} × {d}' for d, n in sorted(dtypes.items()))}")
        if optional:
            print(f"note: {len(optional)} key(s) unused at inference are absent (allowed)")
        verdict = "OK" if not (missing or misshaped) else "FAILED"
        print(f"check {verdict}: {len(missing)} missing, {len(misshaped)} mis-shaped, "
              f"{len(unexpected)} unexpected")
    return len(missing) + len(misshaped)


def check(args):
    path = args.check
    if os.path.isdir(path):
        errors = check_model_dir(path, args.config)
    elif path.endswith(".safetensors"):
        errors = check_safetensors(path, load_config(args.config))
    else:
        config = load_config(args.config)
        tensors = load_checkpoint(path)
        entries = {k: (str(v.dtype).replace("torch.", ""), tuple(v.shape)) for k, v in tensors.items()}
        list_entries(entries)
        print(f"{len(entries)} tensors")
        errors = check_found(entries, config, path, quiet=False)
    return 1 if errors else 0


def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Convert MVDream's sd-v2.1-base-4view.pt into an Articulate3D model directory, "
                    "or --check one.")
    parser.add_argument("checkpoint", nargs="?", help="the torch checkpoint (.pt) to convert")
    parser.add_argument("--out", help="model directory to create")
    parser.add_argument("--vocab", help=f"the CLIP BPE vocabulary ({VOCAB_FILE}) to copy in")
    parser.add_argument("--config", help="model.json (or a directory holding one) describing the "
                        "architecture; default: sd-v2.1-base-4view")
    parser.add_argument("--dtype", choices=["f32", "f16", "bf16"], default="f32",
                        help="storage dtype of the weights (schedule buffers stay f32); default f32")
    parser.add_argument("--drop-unused", action="store_true",
                        help="leave out keys inference never reads: the last text layer, "
                        "text_projection, logit_scale and the 12 schedule buffers")
    parser.add_argument("--allow-other-vocab", action="store_true",
                        help="accept a vocabulary whose sha256 is not the CLIP one")
    parser.add_argument("--source-sha256", help="record the checkpoint's verified sha256 in the metadata")
    parser.add_argument("--force", action="store_true", help="replace a non-empty --out directory")
    parser.add_argument("--check", metavar="PATH",
                        help="list and validate a model directory, .safetensors or .pt file")
    args = parser.parse_args(argv)
    try:
        if args.check:
            return check(args)
        if not (args.checkpoint and args.out and args.vocab):
            parser.error("converting needs CHECKPOINT, --out and --vocab (or use --check PATH)")
        return convert(args)
    except ConversionError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
