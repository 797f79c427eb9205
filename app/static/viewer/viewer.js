// The viewer: speech in (a file, the microphone, or the example), the bundle's skeleton gesturing in 3D with
// the audio in sync. It speaks only to this service: every script and asset comes from /static.
import * as THREE from 'three';
import { BVHLoader } from 'three/addons/loaders/BVHLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const player = $('player');
const state = { mixer: null, bones: [], limbs: [], duration: 0, clock: new THREE.Timer(), manual: 0,
                playing: false, words: [], lastBody: null, lastQuery: null, live: null };

// ---- the scene ------------------------------------------------------------------------------------------
const holder = $('canvas-holder');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
holder.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xeef1f5);
const camera = new THREE.PerspectiveCamera(40, 1, 1, 5000);
camera.position.set(0, 125, 250);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 105, 0);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(100, 300, 200);
scene.add(sun);
scene.add(new THREE.GridHelper(400, 20, 0xb8c0cc, 0xd5dae2));
const figure = new THREE.Group();
scene.add(figure);
const limbMaterial = new THREE.MeshStandardMaterial({ color: 0x2d3a55, roughness: 0.6 });
const jointMaterial = new THREE.MeshStandardMaterial({ color: 0xc4501b, roughness: 0.5 });
const unitLimb = new THREE.CylinderGeometry(1, 1, 1, 10).translate(0, 0.5, 0);
const unitJoint = new THREE.SphereGeometry(1, 14, 10);

function resize() {
  const { clientWidth: w, clientHeight: h } = holder;
  renderer.setSize(w, h, false);
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

// A clear figure: a capsule along every bone and a ball at every joint, placed from the bones each frame.
function buildFigure(bones) {
  figure.clear();
  state.bones = bones;
  state.limbs = [];
  for (const bone of bones) {
    const ball = new THREE.Mesh(unitJoint, jointMaterial);
    ball.scale.setScalar(bone.name.includes('Head') ? 7 : 2.2);
    figure.add(ball);
    const limb = bone.parent && bone.parent.isBone ? new THREE.Mesh(unitLimb, limbMaterial) : null;
    if (limb) figure.add(limb);
    state.limbs.push({ bone, ball, limb });
  }
}

const a = new THREE.Vector3(), b = new THREE.Vector3(), up = new THREE.Vector3(0, 1, 0);
function placeFigure() {
  if (state.bones.length) state.bones[0].updateMatrixWorld(true);
  for (const { bone, ball, limb } of state.limbs) {
    bone.getWorldPosition(a);
    ball.position.copy(a);
    if (!limb) continue;
    bone.parent.getWorldPosition(b);
    const length = a.distanceTo(b);
    limb.visible = length > 0.5;
    limb.position.copy(b);
    limb.scale.set(1.6, length, 1.6);
    limb.quaternion.setFromUnitVectors(up, a.clone().sub(b).normalize());
  }
}

// ---- time: the audio element's clock drives the animation when there is audio -----------------------
function now() {
  state.clock.update();
  if (player.src) return player.currentTime;  // the audio's clock (0 while it loads), never a clock of its own
  if (state.playing) state.manual = Math.min(state.duration, state.manual + state.clock.getDelta());
  else state.clock.getDelta();
  return state.manual;
}

function tick() {
  requestAnimationFrame(tick);
  const t = now();
  if (state.mixer) state.mixer.setTime(Math.min(t, Math.max(state.duration - 1e-3, 0)));
  if (state.mixer || state.live) placeFigure();
  if (state.duration) {
    $('scrub').value = t;
    $('clock').textContent = `${t.toFixed(2)} / ${state.duration.toFixed(2)} s`;
    for (const span of $('words').children) {
      span.classList.toggle('now', t >= +span.dataset.start && t < +span.dataset.end);
    }
    if (state.playing && !player.src && t >= state.duration) setPlaying(false);
  }
  renderer.render(scene, camera);
}
requestAnimationFrame(tick);

// What a test (or a curious user in the console) can read: the animation's time and the audio's.
window.gestureViewer = {
  get time() { return state.mixer ? state.mixer.time : 0; },
  get audioTime() { return player.currentTime; },
  get playing() { return state.playing; },
  get duration() { return state.duration; },
  get words() { return state.words.map((w) => w.word); },
  bonePosition(name) {
    const bone = state.bones.find((x) => x.name === name);
    if (!bone) return null;
    bone.getWorldPosition(a);
    return [a.x, a.y, a.z];
  },
};

// ---- talking to the service ---------------------------------------------------------------------------
function headers() {
  const key = sessionStorage.getItem('gesture-api-key');
  return key ? { Authorization: `Bearer ${key}` } : {};
}

async function call(url, options = {}) {
  const response = await fetch(url, { ...options, headers: { ...headers(), ...(options.headers || {}) } });
  if (response.ok) return response;
  let problem;
  try { problem = await response.json(); } catch { problem = { title: response.statusText, detail: '' }; }
  const askKey = response.status === 401 && !sessionStorage.getItem('gesture-api-key');
  if (response.status === 401) $('key-section').hidden = false;
  // Without a key yet, a 401 is the first step, not a failure: say what to do rather than show the refusal.
  const error = new Error(askKey ? 'This service needs an API key: paste it under "API key" and press "Use key".'
    : `${problem.title || response.status}: ${problem.detail || ''}`);
  error.problem = problem;
  throw error;
}

function showError(error) {
  $('error').hidden = false;
  $('error').textContent = error.message;
  $('status').textContent = 'Something went wrong; the message says what to change.';
}

function say(text) {
  $('error').hidden = true;
  $('status').textContent = text;
}

async function loadModels() {
  try {
    const { default: fallback, models } = await (await call('/v1/models')).json();
    $('model').replaceChildren(...models.filter((m) => m.state === 'ready').map((m) => {
      const option = new Option(`${m.name} ${m.version || ''}`.trim(), m.name);
      option.selected = m.name === fallback;
      return option;
    }));
  } catch (error) {
    showError(error);
  }
}

function query(format) {
  const params = new URLSearchParams({ format, fps: $('fps').value });
  if ($('model').value) params.set('model', $('model').value);
  if ($('seed').value !== '') params.set('seed', $('seed').value);
  return params;
}

// ---- playing a motion -----------------------------------------------------------------------------------
function showMotion(bvhText, audioBlob) {
  const result = new BVHLoader().parse(bvhText);
  scene.remove(...scene.children.filter((c) => c.isBone));
  scene.add(result.skeleton.bones[0]);
  buildFigure(result.skeleton.bones);
  state.mixer = new THREE.AnimationMixer(result.skeleton.bones[0]);  // tracks find their bones by name
  state.mixer.clipAction(result.clip).play();
  state.duration = result.clip.duration;
  state.manual = 0;
  if (audioBlob) {
    if (player.src) URL.revokeObjectURL(player.src);
    player.src = URL.createObjectURL(audioBlob);
  } else {
    stopAudio();
  }
  $('scrub').max = state.duration;
  $('scrub').disabled = false;
  $('play').disabled = false;
  setPlaying(true);
}

function stopAudio() {
  player.pause();
  if (player.src) URL.revokeObjectURL(player.src);
  player.removeAttribute('src');
  player.load();  // runs the media load algorithm: the old audio stops for good
}

player.addEventListener('ended', () => setPlaying(false));

function setPlaying(on) {
  state.playing = on;
  $('play').textContent = on ? '❚❚' : '▶';
  if (player.src) {
    if (on) player.play().catch((error) => { state.playing = false; say(`Press ▶ to play (${error.message}).`); });
    else player.pause();
  }
}

$('play').addEventListener('click', () => {
  if (!state.playing && now() >= state.duration - 0.05) seek(0);
  setPlaying(!state.playing);
});
$('scrub').addEventListener('input', (event) => seek(+event.target.value));
function seek(t) {
  if (player.src) player.currentTime = t;
  state.manual = t;
}

function showWords(words) {
  state.words = words;
  const total = Math.max(state.duration, 1e-6);
  $('words').replaceChildren(...words.map((w) => {
    const span = document.createElement('span');
    span.textContent = w.word;
    span.style.left = `${(100 * w.start) / total}%`;
    span.dataset.start = w.start;
    span.dataset.end = w.end;
    span.title = `${w.word}: ${w.start.toFixed(2)}–${w.end.toFixed(2)} s`;
    span.addEventListener('click', () => seek(w.start));
    return span;
  }));
}

function showFacts(response, transcriptFormat) {
  $('fact-seed').textContent = response.headers.get('X-Gesture-Seed') || '–';
  $('fact-model').textContent = response.headers.get('X-Gesture-Model') || '–';
  $('fact-transcript').textContent = transcriptFormat || response.headers.get('X-Gesture-Transcript') || '–';
  $('fact-frames').textContent = `${response.headers.get('X-Gesture-Frames') || '–'} at ${response.headers.get('X-Gesture-FPS') || '–'} FPS`;
}

async function generate(audio, transcript) {
  if (!audio) { showError(new Error('No audio: choose a WAV file, record one, or try the example.')); return; }
  say('Generating…');
  const body = new FormData();
  body.append('audio', audio, audio.name || 'speech.wav');
  if (transcript) body.append('transcript', transcript, transcript.name || 'transcript');
  try {
    const params = query('bvh');
    const response = await call(`/v1/gestures?${params}`, { method: 'POST', body });
    const bvh = await response.text();
    showMotion(bvh, audio);
    showFacts(response, null);
    // Same seed for the JSON download, so it is the same motion.
    params.set('seed', response.headers.get('X-Gesture-Seed'));
    state.lastBody = { audio, transcript };
    state.lastQuery = params;
    const link = $('download-bvh');
    if (link.href) URL.revokeObjectURL(link.href);
    link.href = URL.createObjectURL(new Blob([bvh], { type: 'text/plain' }));
    link.hidden = false;
    $('download-json').hidden = false;
    showWords([]);
    if (transcript) {
      const read = await call(`/v1/transcripts?duration=${state.duration + 1}`, { method: 'POST', body: transcript });
      const words = await read.json();
      showWords(words.words);
      $('fact-transcript').textContent = `${words.format}, ${words.words.length} words`;
    }
    say(`Playing ${state.duration.toFixed(1)} s of gestures.`);
  } catch (error) {
    showError(error);
  }
}

$('generate').addEventListener('click', () => generate($('audio').files[0] || state.recorded, $('transcript').files[0]));
$('audio').addEventListener('change', () => { state.recorded = null; });  // a file chosen after a recording wins

$('download-json').addEventListener('click', async () => {
  if (!state.lastBody) return;
  const params = new URLSearchParams(state.lastQuery);
  params.set('format', 'json');
  const body = new FormData();
  body.append('audio', state.lastBody.audio, state.lastBody.audio.name || 'speech.wav');
  if (state.lastBody.transcript) body.append('transcript', state.lastBody.transcript, state.lastBody.transcript.name || 'transcript');
  try {
    const blob = await (await call(`/v1/gestures?${params}`, { method: 'POST', body })).blob();
    const link = document.createElement('a');
    link.href = URL.createObjectURL(blob);
    link.download = 'gestures.json';
    link.click();
    setTimeout(() => URL.revokeObjectURL(link.href), 10000);
  } catch (error) {
    showError(error);
  }
});

$('example').addEventListener('click', async () => {
  try {
    say('Fetching the example…');
    const [audio, words] = await Promise.all([
      call('/examples/speech.wav').then((r) => r.blob()),
      call('/examples/words.TextGrid').then((r) => r.blob()),
    ]);
    await generate(new File([audio], 'speech.wav', { type: 'audio/wav' }), new File([words], 'words.TextGrid'));
  } catch (error) {
    showError(error);
  }
});

$('save-key').addEventListener('click', () => {
  sessionStorage.setItem('gesture-api-key', $('api-key').value.trim());
  $('key-section').hidden = true;
  say('Key saved for this tab.');
  loadModels();
});

// ---- the microphone: a recording becomes a WAV upload; live sends it as it is spoken -------------------
function wavFromSamples(samples, rate) {
  const data = new DataView(new ArrayBuffer(44 + samples.length * 2));
  const text = (offset, s) => [...s].forEach((c, i) => data.setUint8(offset + i, c.charCodeAt(0)));
  text(0, 'RIFF'); data.setUint32(4, 36 + samples.length * 2, true); text(8, 'WAVEfmt ');
  data.setUint32(16, 16, true); data.setUint16(20, 1, true); data.setUint16(22, 1, true);
  data.setUint32(24, rate, true); data.setUint32(28, rate * 2, true); data.setUint16(32, 2, true);
  data.setUint16(34, 16, true); text(36, 'data'); data.setUint32(40, samples.length * 2, true);
  samples.forEach((s, i) => data.setInt16(44 + i * 2, Math.max(-1, Math.min(1, s)) * 32767, true));
  return new Blob([data], { type: 'audio/wav' });
}

async function microphone(onSamples) {
  const stream = await navigator.mediaDevices.getUserMedia({ audio: { channelCount: 1 } });
  const context = new AudioContext();
  await context.audioWorklet.addModule('/static/viewer/microphone-tap.js');
  const source = context.createMediaStreamSource(stream);
  const tap = new AudioWorkletNode(context, 'microphone-tap');
  tap.port.onmessage = (event) => onSamples(event.data);
  source.connect(tap);
  tap.connect(context.destination);  // in the graph, so it is run; it outputs silence
  return { rate: context.sampleRate, stop: () => { tap.disconnect(); source.disconnect(); stream.getTracks().forEach((t) => t.stop()); context.close(); } };
}

$('record').addEventListener('click', async () => {
  const button = $('record');
  if (state.recording) {
    const { mic, chunks } = state.recording;
    mic.stop();
    state.recording = null;
    button.textContent = '● Record';
    button.classList.remove('recording');
    const samples = new Float32Array(chunks.reduce((n, c) => n + c.length, 0));
    chunks.reduce((offset, c) => { samples.set(c, offset); return offset + c.length; }, 0);
    state.recorded = new File([wavFromSamples(samples, mic.rate)], 'recording.wav', { type: 'audio/wav' });
    // The newest audio is the one meant: a file chosen before, and its transcript, are dropped.
    $('audio').value = '';
    $('transcript').value = '';
    say(`Recorded ${(samples.length / mic.rate).toFixed(1)} s; press Generate gestures.`);
    return;
  }
  try {
    const chunks = [];
    const mic = await microphone((s) => chunks.push(s));
    state.recording = { mic, chunks };
    button.textContent = '■ Stop';
    button.classList.add('recording');
    say('Recording… press Stop when done.');
  } catch (error) {
    showError(new Error(`The microphone is not available (${error.message}); choose a WAV file instead.`));
  }
});

// Live: WS /v1/live with the skeleton's rotations as quaternions applied to the bundle's skeleton.
$('live').addEventListener('click', async () => {
  if (state.live) { state.live.finish(); return; }
  try {
    const model = $('model').value;
    const skeleton = await (await call(`/v1/models/${encodeURIComponent(model)}/skeleton.bvh`)).text();
    const result = new BVHLoader().parse(skeleton);
    scene.remove(...scene.children.filter((c) => c.isBone));
    scene.add(result.skeleton.bones[0]);
    buildFigure(result.skeleton.bones);
    state.mixer = null;
    stopAudio();
    setPlaying(false);
    state.duration = 0;
    const params = new URLSearchParams({ rotation: 'quaternion', fps: $('fps').value, model });
    if ($('seed').value !== '') params.set('seed', $('seed').value);
    const socket = new WebSocket(`${location.protocol === 'https:' ? 'wss' : 'ws'}://${location.host}/v1/live?${params}`);
    socket.binaryType = 'arraybuffer';
    let joints = [];
    const byName = Object.fromEntries(result.skeleton.bones.map((bone) => [bone.name, bone]));
    let mic = null;
    let stopped = false;
    const finish = () => {
      stopped = true;
      if (mic) mic.stop();
      mic = null;
      if (socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify({ type: 'end' }));
      else socket.close();
    };
    state.live = { finish };
    $('live').textContent = '■ Stop live';
    socket.onopen = async () => {
      if (stopped) { socket.close(); return; }  // stopped before the connection opened
      try {
        mic = await microphone((samples) => { if (socket.readyState === WebSocket.OPEN) socket.send(samples.buffer); });
        if (stopped) { mic.stop(); socket.close(); return; }
        const start = { type: 'start', sample_rate: mic.rate, channels: 1, encoding: 'float32le' };
        const key = sessionStorage.getItem('gesture-api-key');
        if (key) start.api_key = key;
        socket.send(JSON.stringify(start));
        say('Live: speak; the figure follows about a second behind.');
      } catch (error) {
        showError(new Error(`The microphone is not available (${error.message}).`));
        socket.close();
      }
    };
    socket.onmessage = (event) => {
      const message = JSON.parse(event.data);
      if (message.type === 'header') {
        joints = message.joints;
        $('fact-seed').textContent = message.seed;
        $('fact-model').textContent = `${message.model.name}/${message.model.version}`;
        $('fact-transcript').textContent = 'live';
      } else if (message.type === 'frame') {
        joints.forEach((name, j) => {
          const [w, x, y, z] = message.rotations.slice(4 * j, 4 * j + 4);
          if (byName[name]) byName[name].quaternion.set(x, y, z, w);
        });
        $('fact-frames').textContent = `${message.index + 1} at ${$('fps').value} FPS`;
      } else if (message.type === 'error') {
        showError(new Error(`${message.status}: ${message.detail}`));
      }
    };
    socket.onclose = () => {
      if (mic) mic.stop();
      state.live = null;
      $('live').textContent = 'Live from the microphone';
      if ($('error').hidden) say('The live session ended.');
    };
  } catch (error) {
    showError(error);
  }
});

// ---- a job's results ------------------------------------------------------------------------------------
$('load-job').addEventListener('click', async () => {
  const id = $('job-id').value.trim();
  try {
    const job = await (await call(`/v1/jobs/${encodeURIComponent(id)}`)).json();
    const list = $('job-items');
    list.replaceChildren(...job.items.map((item) => {
      const entry = document.createElement('li');
      entry.textContent = `${item.name}: ${item.status} `;
      if (item.status === 'succeeded' && job.options.format === 'bvh' && !job.options.robot) {
        const play = document.createElement('button');
        play.textContent = 'play';
        play.addEventListener('click', async () => {
          try {
            const response = await call(item.result);
            showMotion(await response.text(), $('audio').files[0] || null);
            showWords([]);
            showFacts(response, 'from the job');
            say(`Playing ${item.name} from job ${id.slice(0, 8)}… (choose its WAV above to hear it).`);
          } catch (error) {
            showError(error);
          }
        });
        entry.append(play);
      } else if (item.status === 'failed') {
        entry.append(item.error && item.error.detail ? item.error.detail : 'failed');
      }
      return entry;
    }));
    say(`Job ${job.status}: ${job.items.length} item${job.items.length === 1 ? '' : 's'}${job.options.format === 'bvh' ? '' : ` (format ${job.options.format}: downloads only)`}.`);
  } catch (error) {
    showError(error);
  }
});

loadModels();
