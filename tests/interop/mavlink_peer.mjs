// An independent MAVLink 2 implementation (node-mavlink) on the other side of our
// frames. Usage:
//   node mavlink_peer.mjs read FILE [PASSPHRASE]   frames in FILE -> JSON on stdout
//   node mavlink_peer.mjs write FILE [PASSPHRASE]  five HIL_ACTUATOR_CONTROLS -> FILE
// With a passphrase, `read` checks signatures against its SHA-256 key and `write`
// signs (link id 0, increasing timestamps).
import { readFileSync, writeFileSync } from 'node:fs'
import { Readable } from 'node:stream'
import {
  MavLinkPacketSplitter,
  MavLinkPacketParser,
  MavLinkProtocolV2,
  MavLinkPacketSignature,
  minimal,
  common,
} from 'node-mavlink'

const REGISTRY = { ...minimal.REGISTRY, ...common.REGISTRY }
const [mode, path, passphrase] = process.argv.slice(2)
const key = passphrase ? MavLinkPacketSignature.key(passphrase) : null
const plain = (value) =>
  JSON.parse(JSON.stringify(value, (_, v) => (typeof v === 'bigint' ? v.toString() : v)))

if (mode === 'read') {
  const out = []
  let crcErrors = 0
  const splitter = new MavLinkPacketSplitter({}, { onCrcError: () => { crcErrors += 1 } })
  const reader = Readable.from([readFileSync(path)]).pipe(splitter).pipe(new MavLinkPacketParser())
  reader.on('data', (packet) => {
    const clazz = REGISTRY[packet.header.msgid]
    const entry = {
      msgid: packet.header.msgid,
      sysid: packet.header.sysid,
      compid: packet.header.compid,
      seq: packet.header.seq,
      signed: packet.signature !== null && packet.signature !== undefined,
      valid: packet.signature && key ? packet.signature.matches(key) : null,
    }
    if (clazz) {
      entry.name = clazz.MSG_NAME
      entry.fields = plain(packet.protocol.data(packet.payload, clazz))
    }
    out.push(entry)
  })
  reader.on('end', () => process.stdout.write(JSON.stringify({ crcErrors, packets: out })))
} else if (mode === 'write') {
  const protocol = key
    ? new MavLinkProtocolV2(1, 1, MavLinkProtocolV2.IFLAG_SIGNED)
    : new MavLinkProtocolV2(1, 1)
  const frames = []
  const now = Date.now()
  for (let i = 0; i < 5; i++) {
    const m = new common.HilActuatorControls()
    m.timeUsec = BigInt(1000 + 2000 * i)
    m.controls = Array.from({ length: 16 }, (_, j) => (j < 4 ? 0.125 * (j + 1) + 0.0625 * i : 0))
    m.mode = 128 | 1
    m.flags = 0n
    let frame = protocol.serialize(m, i)
    if (key) frame = protocol.sign(frame, 0, key, now + i)
    frames.push(frame)
  }
  writeFileSync(path, Buffer.concat(frames))
} else {
  process.stderr.write(`unknown mode ${mode}\n`)
  process.exit(2)
}
