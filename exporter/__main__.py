"""`python -m exporter <command>`: one module per command, imported only when it runs."""

from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "synth": "Write a demo corpus in the GENEA layout (speech, transcripts, 60 FPS BVH).",
    "dataset": "Build aligned 20 FPS features and motion from a GENEA-layout folder.",
    "train": "Train the speech-gesture GAN on a features folder.",
    "export": "Export a trained run to a model bundle (ONNX) with a parity check.",
    "reexport": "Rewrite a bundle's graphs with this exporter, from the bundle's own weights.",
    "ablate": "Train, export and evaluate the paper's ablations alike; write the table.",
    "evaluate": "Print acceleration, jerk and RMSE of a bundle against ground truth.",
    "stats": "Print how a corpus moves (speed, acceleration, jerk) beside real conversational motion.",
    "text-encoder": "Export a Hugging Face BERT-family encoder to ONNX with its tokenizer.",
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(prog="python -m exporter", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # Only the chosen command's module is imported, so `synth --help` does not pay for torch.
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, help_text in COMMANDS.items():
        command_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = importlib.import_module(f"exporter.{name.replace('-', '_')}")
            module.add_arguments(command_parser)
            command_parser.set_defaults(module=module)
    args = parser.parse_args(argv)
    from app.errors import GestureError
    from exporter.errors import ExporterError

    try:
        return int(args.module.run(args))
    except (ExporterError, GestureError) as exc:  # the one place errors become exit codes; bad input is no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a path that cannot be read or written: a file where a folder goes, permissions, space
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"error: {where}{exc.strerror or exc}; check the paths given (--out, the input folder) and that they "
              "can be written", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # each command writes through temporary names: nothing half-written is left
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
