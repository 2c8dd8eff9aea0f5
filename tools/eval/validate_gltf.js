const v = require(require('child_process').execSync('npm root -g').toString().trim() + '/gltf-validator');
const fs = require('fs');
(async () => {
  let bad = 0;
  for (const f of process.argv.slice(2)) {
    const r = await v.validateBytes(new Uint8Array(fs.readFileSync(f)), {uri: f, maxIssues: 100});
    const i = r.issues;
    console.log(`${f}: errors ${i.numErrors} warnings ${i.numWarnings} infos ${i.numInfos} hints ${i.numHints}`);
    for (const m of i.messages) if (m.severity <= 1) console.log('   ', m.severity, m.code, m.pointer, m.message);
    if (i.numErrors || i.numWarnings) bad = 1;
  }
  process.exit(bad);
})();
