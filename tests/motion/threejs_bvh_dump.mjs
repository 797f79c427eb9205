// Parse a BVH file with three.js's BVHLoader and print what it made of it as JSON (for test_bvh_consumers.py).
//
//   node threejs_bvh_dump.mjs THREE_PACKAGE_DIR FILE.bvh
//
// THREE_PACKAGE_DIR is an installed `three` package (the folder holding its package.json). The output lists the
// bones in the loader's order (End Sites included, named "ENDSITE") with their parent index and rest position,
// and every keyframe track (name, times, values: positions x y z, quaternions x y z w), plus console errors.
import { readFileSync } from 'node:fs';
import { join } from 'node:path';
import { pathToFileURL } from 'node:url';

const [threeDir, file] = process.argv.slice(2);
const errors = [];
for (const level of ['error', 'warn']) {
	console[level] = (...args) => errors.push(args.join(' '));
}
const { BVHLoader } = await import(pathToFileURL(join(threeDir, 'examples/jsm/loaders/BVHLoader.js')).href);
const { skeleton, clip } = new BVHLoader().parse(readFileSync(file, 'utf8'));
const bones = skeleton.bones.map((bone) => ({
	name: bone.name,
	parent: skeleton.bones.indexOf(bone.parent),
	position: bone.position.toArray(),
}));
const tracks = clip.tracks.map((track) => ({
	name: track.name,
	type: track.ValueTypeName,
	times: Array.from(track.times),
	values: Array.from(track.values),
}));
const version = JSON.parse(readFileSync(join(threeDir, 'package.json'), 'utf8')).version;
process.stdout.write(JSON.stringify({ three: version, duration: clip.duration, bones, tracks, errors }));
