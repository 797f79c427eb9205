// The microphone's samples, handed to the page in blocks of 4096 (about 85 ms at 48 kHz).
// An AudioWorklet runs on the audio thread; ScriptProcessorNode, which it replaces, is deprecated.
class MicrophoneTap extends AudioWorkletProcessor {
  constructor() {
    super();
    this.block = new Float32Array(4096);
    this.filled = 0;
  }

  process(inputs) {
    const samples = inputs[0] && inputs[0][0];  // the first channel; silence while there is no input
    if (!samples) return true;
    let read = 0;
    while (read < samples.length) {
      const n = Math.min(samples.length - read, this.block.length - this.filled);
      this.block.set(samples.subarray(read, read + n), this.filled);
      this.filled += n;
      read += n;
      if (this.filled === this.block.length) {
        this.port.postMessage(this.block.slice());
        this.filled = 0;
      }
    }
    return true;
  }
}

registerProcessor('microphone-tap', MicrophoneTap);
